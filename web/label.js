// Grasp-box labelling page: boxes are kept in the label file's normalised form,
// [cls, cx, cy, w, h], or for oriented boxes (label-ui --obb) [cls, x1, y1, ..., x4, y4]
// with the corners in order around the box.
(() => {
  "use strict";
  const canvas = document.getElementById("canvas");
  const ctx = canvas.getContext("2d");
  const progressEl = document.getElementById("progress");
  const classesEl = document.getElementById("classes");
  const statusEl = document.getElementById("status");
  const img = new Image();
  let state = null, index = 0, boxes = [], cls = 0, drag = null;

  // Corners in image pixels, [[x, y] x 4], of a box of either form.
  function corners(b, W, H) {
    if (b.length === 9) return [0, 1, 2, 3].map((k) => [b[1 + 2 * k] * W, b[2 + 2 * k] * H]);
    const [, cx, cy, w, h] = b;
    const x0 = (cx - w / 2) * W, x1 = (cx + w / 2) * W, y0 = (cy - h / 2) * H, y1 = (cy + h / 2) * H;
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]];
  }

  // The box dragged from p0 to p1 (normalised), in this dataset's form.
  function dragged(p0, p1) {
    const [x0, x1] = [Math.min(p0[0], p1[0]), Math.max(p0[0], p1[0])];
    const [y0, y1] = [Math.min(p0[1], p1[1]), Math.max(p0[1], p1[1])];
    if (state.obb) return [cls, x0, y0, x1, y0, x1, y1, x0, y1];
    return [cls, (x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0];
  }

  // Turn an oriented box about its centre by `deg` (clockwise on screen), in pixels so a
  // right angle stays one on a frame that is not square. A turn that would put a corner
  // off the image is refused: the saved label would have to be clipped out of shape.
  function turned(b, deg) {
    const W = img.naturalWidth, H = img.naturalHeight, a = deg * Math.PI / 180;
    const c = corners(b, W, H);
    const mx = c.reduce((s, p) => s + p[0], 0) / 4, my = c.reduce((s, p) => s + p[1], 0) / 4;
    const out = [b[0]];
    for (const [x, y] of c) {
      const u = mx + (x - mx) * Math.cos(a) - (y - my) * Math.sin(a);
      const v = my + (x - mx) * Math.sin(a) + (y - my) * Math.cos(a);
      if (u < 0 || u > W || v < 0 || v > H) return null;
      out.push(u / W, v / H);
    }
    return out;
  }

  // The angle of a box's first side, in degrees clockwise from the image's x axis.
  function angleOf(b) {
    const c = corners(b, img.naturalWidth, img.naturalHeight);
    return Math.atan2(c[1][1] - c[0][1], c[1][0] - c[0][0]) * 180 / Math.PI;
  }

  async function loadState() {
    state = await (await fetch("api/state")).json();
    index = state.next;
    for (const row of document.querySelectorAll(".obb-only")) row.hidden = !state.obb;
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
    for (const b of all) {
      ctx.strokeStyle = ctx.fillStyle = "#ff4040";
      const c = corners(b, canvas.width, canvas.height);
      ctx.beginPath();
      ctx.moveTo(c[0][0], c[0][1]);
      for (const [x, y] of c.slice(1)) ctx.lineTo(x, y);
      ctx.closePath();
      ctx.stroke();
      const top = c.reduce((p, q) => (q[1] < p[1] ? q : p));
      ctx.fillText(state.names[b[0]], top[0], Math.max(12, top[1] - 3));
    }
    const f = state.frames[index];
    const done = state.frames.filter((x) => x.labelled).length;
    const turn = state.obb && boxes.length ? `  ·  last box at ${angleOf(boxes[boxes.length - 1]).toFixed(0)}°` : "";
    progressEl.textContent = `frame ${index + 1}/${state.frames.length} (${f.stem}, ${f.split})` +
      `  ·  ${done} labelled  ·  ${f.labelled ? "saved" : f.skipped ? "skipped" : "new"}` + turn;
    for (const s of classesEl.children) s.className = (+s.dataset.i === cls) ? "active" : "";
  }

  function norm(ev) {
    // The content box, inside the border: pixel-exact boxes whatever the CSS.
    const r = canvas.getBoundingClientRect();
    const x = ev.clientX - r.left - canvas.clientLeft, y = ev.clientY - r.top - canvas.clientTop;
    return [Math.min(1, Math.max(0, x / canvas.clientWidth)),
            Math.min(1, Math.max(0, y / canvas.clientHeight))];
  }
  canvas.addEventListener("mousedown", (ev) => { const p = norm(ev); drag = { p0: p, p1: p, box: dragged(p, p) }; });
  canvas.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    drag.p1 = norm(ev);
    drag.box = dragged(drag.p0, drag.p1);
    draw();
  });
  window.addEventListener("mouseup", () => {
    if (drag && Math.abs(drag.p1[0] - drag.p0[0]) > 0.003 && Math.abs(drag.p1[1] - drag.p0[1]) > 0.003) boxes.push(drag.box);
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

  const TURNS = { "[": -5, "]": 5, "{": -1, "}": 1 };  // degrees; Shift gives { and }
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
    } else if (state.obb && TURNS[ev.key] !== undefined && boxes.length) {
      const b = turned(boxes[boxes.length - 1], TURNS[ev.key]);
      statusEl.textContent = b ? "" : "turning it further would put a corner off the image";
      if (b) boxes[boxes.length - 1] = b;
      draw();
    } else return;
    ev.preventDefault();
  });
  loadState();
})();
