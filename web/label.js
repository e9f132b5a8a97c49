// Grasp-box labelling page: boxes are kept in normalised YOLO form [cls, cx, cy, w, h].
(() => {
  "use strict";
  const canvas = document.getElementById("canvas");
  const ctx = canvas.getContext("2d");
  const progressEl = document.getElementById("progress");
  const classesEl = document.getElementById("classes");
  const statusEl = document.getElementById("status");
  const img = new Image();
  let state = null, index = 0, boxes = [], cls = 0, drag = null;

  async function loadState() {
    state = await (await fetch("api/state")).json();
    index = state.next;
    classesEl.innerHTML = state.names.map((n, i) => `<span data-i="${i}">${i + 1}: ${n}</span>`).join("");
    await show(index);
  }

  async function show(i) {
    index = Math.max(0, Math.min(state.frames.length - 1, i));
    boxes = (await (await fetch(`api/labels/${index}`)).json()).boxes;
    await new Promise((resolve) => { img.onload = resolve; img.src = `api/frame/${index}.jpg`; });
    canvas.width = img.naturalWidth * 2; canvas.height = img.naturalHeight * 2;
    draw();
  }

  function draw() {
    ctx.drawImage(img, 0, 0, canvas.width, canvas.height);
    const all = drag ? boxes.concat([drag.box]) : boxes;
    ctx.lineWidth = 2; ctx.font = "14px sans-serif";
    for (const [c, cx, cy, w, h] of all) {
      ctx.strokeStyle = ctx.fillStyle = "#ff4040";
      const x = (cx - w / 2) * canvas.width, y = (cy - h / 2) * canvas.height;
      ctx.strokeRect(x, y, w * canvas.width, h * canvas.height);
      ctx.fillText(state.names[c], x, Math.max(12, y - 3));
    }
    const f = state.frames[index];
    const done = state.frames.filter((x) => x.labelled).length;
    progressEl.textContent = `frame ${index + 1}/${state.frames.length} (${f.stem}, ${f.split})` +
      `  ·  ${done} labelled  ·  ${f.labelled ? "saved" : f.skipped ? "skipped" : "new"}`;
    for (const s of classesEl.children) s.className = (+s.dataset.i === cls) ? "active" : "";
  }

  function norm(ev) {
    // The content box, inside the border: pixel-exact boxes whatever the CSS.
    const r = canvas.getBoundingClientRect();
    const x = ev.clientX - r.left - canvas.clientLeft, y = ev.clientY - r.top - canvas.clientTop;
    return [Math.min(1, Math.max(0, x / canvas.clientWidth)),
            Math.min(1, Math.max(0, y / canvas.clientHeight))];
  }
  canvas.addEventListener("mousedown", (ev) => { const p = norm(ev); drag = { p0: p, box: [cls, p[0], p[1], 0, 0] }; });
  canvas.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    const [x0, y0] = drag.p0, [x1, y1] = norm(ev);
    drag.box = [cls, (x0 + x1) / 2, (y0 + y1) / 2, Math.abs(x1 - x0), Math.abs(y1 - y0)];
    draw();
  });
  window.addEventListener("mouseup", () => {
    if (drag && drag.box[3] > 0.003 && drag.box[4] > 0.003) boxes.push(drag.box);
    drag = null; draw();
  });

  async function put(body) {
    const r = await fetch(`api/labels/${index}`, { method: "PUT", body: JSON.stringify(body),
      headers: { "Content-Type": "application/json" } });
    const reply = await r.json();
    statusEl.textContent = reply.error ? "error: " + reply.error : "";
    if (!reply.error) {
      state.frames[index].labelled = !body.skip; state.frames[index].skipped = !!body.skip;
    }
    return !reply.error;
  }

  window.addEventListener("keydown", async (ev) => {
    const k = ev.key.toLowerCase();
    if (k >= "1" && k <= "9" && +k <= state.names.length) {
      cls = +k - 1;
      if (boxes.length) boxes[boxes.length - 1][0] = cls;
      draw();
    } else if (k === "enter" || k === "n") {
      if (await put({ boxes: boxes })) await show(index + 1);
    } else if (k === "p") {
      await show(index - 1);
    } else if (k === "s") {
      if (await put({ skip: true })) await show(index + 1);
    } else if (k === "u") {
      boxes.pop(); draw();
    } else return;
    ev.preventDefault();
  });
  loadState();
})();
