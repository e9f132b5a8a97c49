// RoboGrasp headset page: streams head and controller poses, buttons and axes every XR
// frame to the app over a WebSocket (message format: teleop_app/teleop/xr_messages.py).
// Plain JS, no build step.
(() => {
  "use strict";
  const params = new URLSearchParams(location.search);
  const token = params.get("token");
  const wsBase = (location.protocol === "https:" ? "wss://" : "ws://") + location.host;
  const tokenQuery = token ? "&token=" + encodeURIComponent(token) : "";
  const wsUrl = wsBase + "/ws?client=headset" + tokenQuery;
  const videoUrl = wsBase + "/video?client=headset" + tokenQuery;  // xr_video.js
  const button = document.getElementById("enter-vr");
  const statusEl = document.getElementById("status");
  const supportEl = document.getElementById("support");
  const controlEl = document.getElementById("control");
  const takeButton = document.getElementById("take-control");
  let ws = null;
  let appStatus = {};
  let seq = 0;
  let framesSent = 0;

  function connect() {
    ws = new WebSocket(wsUrl);
    ws.onopen = () => { statusEl.textContent = "connected"; };
    ws.onmessage = (ev) => {
      try { appStatus = JSON.parse(ev.data); } catch (e) { return; }
      if (window.__xrPanels) window.__xrPanels.status(appStatus);  // the headset's board
      showControl(appStatus.control || {});
      statusEl.textContent =
        `connected  engaged=${appStatus.engaged}  recording=${appStatus.recording}\n` +
        `ee=${(appStatus.ee_pos || []).map((v) => v.toFixed(3)).join(", ")}  ` +
        `frames sent=${framesSent}  saved=${appStatus.episodes_saved}`;
    };
    ws.onclose = () => { statusEl.textContent = "disconnected; retrying"; setTimeout(connect, 1000); };
  }
  connect();

  // One operator at a time (teleop_app/teleop/operator.py): a watcher's poses are ignored.
  function showControl(c) {
    if (c.you) controlEl.textContent = "You control the robot.";
    else if (c.taken_by) controlEl.textContent = `Control taken by ${c.taken_by}: you are watching.`;
    else if (c.operator) controlEl.textContent = `Watching: ${c.operator} controls the robot.`;
    else controlEl.textContent = "Nobody controls the robot: your first move takes control.";
    controlEl.className = c.you ? "you" : (c.operator ? "watching" : "");
    takeButton.disabled = !!c.you || !c.operator;
  }
  takeButton.addEventListener("click", () => {
    if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ v: 1, type: "take_control" }));
  });

  function poseOf(transform) {
    const p = transform.position, q = transform.orientation;
    return { p: [p.x, p.y, p.z], q: [q.x, q.y, q.z, q.w] };
  }

  function send(msg) {
    if (ws && ws.readyState === WebSocket.OPEN && ws.bufferedAmount < 65536) {
      ws.send(JSON.stringify(msg));
      framesSent++;
    }
  }

  async function enterVR() {
    const session = await navigator.xr.requestSession("immersive-vr",
      { optionalFeatures: ["local-floor"] });
    const canvas = document.createElement("canvas");
    const gl = canvas.getContext("webgl2", { xrCompatible: true });
    window.__xrCanvas = canvas;  // what the session renders into (emulator screenshots)
    session.updateRenderState({ baseLayer: new XRWebGLLayer(session, gl) });
    let space;
    try { space = await session.requestReferenceSpace("local-floor"); }
    catch (e) { space = await session.requestReferenceSpace("local"); }
    // The camera panels: their own WebSocket, so the pose stream never waits on video.
    let video = null;  // ?video=0: no panels (make bench compares the pose stream without)
    if (params.get("video") !== "0") {
      try {
        video = window.__xrPanels = new window.RoboGraspVideo(gl, videoUrl);
        // Pointing at a detection on the front panel: a prompt, on the pose WebSocket
        // (the operator's only, like motion).
        video.onPoint = (x, y) => {
          if (ws && ws.readyState === WebSocket.OPEN) {
            ws.send(JSON.stringify({ v: 1, type: "prompt_at", camera: "front", x, y }));
          }
        };
      }
      catch (e) { supportEl.textContent = "camera panels unavailable: " + e; }
    }
    button.textContent = "In VR";
    session.addEventListener("end", () => { button.textContent = "Enter VR"; });

    const onFrame = (t, frame) => {
      session.requestAnimationFrame(onFrame);
      const msg = { v: 1, type: "xr_frame", seq: seq++, t: t, controllers: {} };
      const viewer = frame.getViewerPose(space);
      if (viewer) msg.head = poseOf(viewer.transform);
      for (const source of session.inputSources) {
        if (!source.gripSpace || (source.handedness !== "left" && source.handedness !== "right")) continue;
        const pose = frame.getPose(source.gripSpace, space);
        if (!pose) continue;
        const gp = source.gamepad;
        msg.controllers[source.handedness] = Object.assign(poseOf(pose.transform), {
          buttons: gp ? Array.from(gp.buttons, (b) => b.value) : [],
          axes: gp ? Array.from(gp.axes, (a) => Math.max(-1, Math.min(1, a))) : [],
        });
      }
      send(msg);
      // The view is a status colour: the operator looks at the robot, not at the page.
      const layer = session.renderState.baseLayer;
      gl.bindFramebuffer(gl.FRAMEBUFFER, layer.framebuffer);
      const control = appStatus.control || {};
      if (control.operator && !control.you) gl.clearColor(0.1, 0.1, 0.4, 1);  // watching
      else if (appStatus.recording) gl.clearColor(0.45, 0.05, 0.05, 1);
      else if (appStatus.engaged) gl.clearColor(0.05, 0.35, 0.1, 1);
      else gl.clearColor(0.15, 0.15, 0.15, 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      if (video) {
        video.input(session, frame, space);
        if (viewer) video.draw(viewer, layer);
      }
    };
    session.requestAnimationFrame(onFrame);
  }

  button.addEventListener("click", () => {
    enterVR().catch((e) => { supportEl.textContent = "Could not enter VR: " + e; });
  });
  if (navigator.xr) {
    navigator.xr.isSessionSupported("immersive-vr").then((ok) => {
      supportEl.textContent = ok ? "WebXR immersive-vr is available." :
        "This browser has no immersive-vr: open this page in the Quest browser.";
      button.disabled = !ok;
    });
  } else {
    supportEl.textContent = window.isSecureContext ? "No WebXR in this browser." :
      "Not a secure context: use the https:// URL (or --xr-http with adb reverse).";
  }
})();
