// Keyboard teleop: sends one {"type": "key"} message per key press (with auto-repeat)
// over the app's WebSocket; the key map lives in teleop_app/teleop/keyboard.py.
(() => {
  "use strict";
  const token = new URLSearchParams(location.search).get("token");
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host +
    "/ws?client=keyboard" + (token ? "&token=" + encodeURIComponent(token) : "");
  const statusEl = document.getElementById("status");
  const controlEl = document.getElementById("control");
  const takeButton = document.getElementById("take-control");
  const keys = new Set(["w", "a", "s", "d", "r", "f", "q", "e", "z", "c", " ", "Backspace"]);
  let ws = null;
  function connect() {
    ws = new WebSocket(url);
    ws.onmessage = (ev) => {
      const s = JSON.parse(ev.data);
      const c = s.control || {};  // one operator at a time: a watcher's keys are ignored
      controlEl.textContent = c.you ? "You control the robot." :
        c.taken_by ? `Control taken by ${c.taken_by}: you are watching.` :
        c.operator ? `Watching: ${c.operator} controls the robot.` :
        "Nobody controls the robot: your first key takes control.";
      controlEl.className = c.you ? "you" : (c.operator ? "watching" : "");
      takeButton.disabled = !!c.you || !c.operator;
      statusEl.textContent = `ee=${(s.ee_pos || []).map((v) => v.toFixed(3)).join(", ")}  ` +
        `gripper=${s.gripper_command}  recording=${s.recording}  saved=${s.episodes_saved}`;
    };
    ws.onclose = () => { statusEl.textContent = "disconnected; retrying"; setTimeout(connect, 1000); };
  }
  connect();
  takeButton.addEventListener("click", () => {
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ v: 1, type: "take_control" }));
  });
  window.addEventListener("keydown", (ev) => {
    const key = ev.key.length === 1 ? ev.key.toLowerCase() : ev.key;
    if (!keys.has(key) || !ws || ws.readyState !== WebSocket.OPEN) return;
    ev.preventDefault();
    ws.send(JSON.stringify({ v: 1, type: "key", key: key }));
  });
})();
