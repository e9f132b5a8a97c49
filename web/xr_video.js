// RoboGrasp headset page: the camera panels (front and wrist) and a status board (recording
// and its timer, clutch, who controls, safety state, prompt) inside the VR session.
// Frames arrive on /video (teleop_app/server/xr_video.py): one frame set in flight at a
// time, answered with {"type": "drawn", id} once drawn, so stale frames are skipped, never
// queued, and the pose WebSocket never waits behind them. Plain WebGL2, no build step.
// Left controller: X shows / hides the panels, the trigger places them in front of you.
(() => {
  "use strict";
  const PANEL_W = 0.55;          // [m] width of one panel
  const DISTANCE = 1.1;          // [m] in front of the head when placed
  const DROP = 0.25;             // [m] below eye height
  const GAP = 0.05;              // [m] between panels

  const HUD_W = 0.5;             // [m] width of the status board above the panels
  const HUD_PX = [640, 304];     // its canvas: up to 6 lines of 34 px text, legible at 1.2 m

  const state = window.__xrVideo = {
    received: 0, drawn: 0, visible: true, sizes: {}, lastId: 0, errors: 0,
    pointing: null, points: 0, ray: null,
    panelPoint: (x, y) => (window.__xrPanels ? window.__xrPanels.panelPoint(x, y) : null),
  };
  const hudState = window.__xrHud = { lines: [], updates: 0 };

  // The status board's lines from /ws status (the app's /api/status body).
  function hudLines(s) {
    const c = s.control || {};
    const rec = s.recording ? `● REC ${(s.episode_seconds || 0).toFixed(1)} s` +
      ` · ${s.frames || 0} frames` : (s.recorder_state || "idle");
    const run = s.policy_run || {};
    // While a policy drives, the seat is still the operator's (a grip takes over), but the
    // board must not tell them that they are moving the arm.
    const driving = run.state === "policy";
    const who = driving ? "the policy drives" + (c.you ? " · grip to take over" : "") :
      c.you ? "you control the robot" :
      (c.operator ? `watching: ${c.operator} controls` : "nobody controls: move to take it");
    const safety = `safety ${s.safety_state || "?"}` +
      (s.rejected_jumps ? ` · ${s.rejected_jumps} jumps refused` : "") +
      (s.rejected_messages ? ` · ${s.rejected_messages} bad msgs` : "");
    const prompt = s.prompt ? `prompt: ${s.prompt.name || "class " + s.prompt.class}` :
      `prompt: none · target ${s.target || "?"}`;
    const lines = [rec, s.engaged ? "clutch ENGAGED" : "clutch released", who, safety, prompt];
    // A policy run: what it is about to do (its plan is drawn on the front panel too).
    if (run.state === "policy" && run.plan) {
      lines.push(`policy drives · ${run.plan.steps} steps planned · ` +
        (run.plan.closes_in === null ? "gripper stays open" :
          run.plan.closes_in === 0 ? "gripper closed" : `closes in ${run.plan.closes_in}`));
    } else if (run.state === "operator") {
      lines.push("policy paused: you took over (Resume on the dashboard)");
    }
    return lines;
  }

  function makeProgram(gl) {
    const vs = `#version 300 es
      in vec2 a_pos; uniform mat4 u_proj, u_view, u_model; out vec2 v_uv;
      void main() { v_uv = vec2(a_pos.x * 0.5 + 0.5, 0.5 - a_pos.y * 0.5);
                    gl_Position = u_proj * u_view * u_model * vec4(a_pos, 0.0, 1.0); }`;
    const fs = `#version 300 es
      precision mediump float; uniform sampler2D u_tex; in vec2 v_uv; out vec4 o;
      void main() { o = texture(u_tex, v_uv); }`;
    const program = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const shader = gl.createShader(type);
      gl.shaderSource(shader, src);
      gl.compileShader(shader);
      if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
      gl.attachShader(program, shader);
    }
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
    return program;
  }

  // A column-major 4x4: yaw `yaw` about +y, then translate; scaled to (sx, sy).
  function modelMatrix(x, y, z, yaw, sx, sy) {
    const c = Math.cos(yaw), s = Math.sin(yaw);
    return new Float32Array([c * sx, 0, -s * sx, 0, 0, sy, 0, 0, s, 0, c, 0, x, y, z, 1]);
  }

  window.RoboGraspVideo = class {
    constructor(gl, url) {
      this.gl = gl;
      this.program = makeProgram(gl);
      this.textures = {};   // camera -> {tex, w, h}
      this.order = [];
      this.pending = 0;     // id of a frame set uploaded, to answer once drawn
      this.anchor = null;   // {x, y, z, yaw} of the panels' centre
      this.buttons = {};
      const vbo = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, vbo);
      gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 1, -1, -1, 1, 1, 1]), gl.STATIC_DRAW);
      this.vao = gl.createVertexArray();
      gl.bindVertexArray(this.vao);
      const loc = gl.getAttribLocation(this.program, "a_pos");
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, 2, gl.FLOAT, false, 0, 0);
      gl.bindVertexArray(null);
      this.hud = { canvas: document.createElement("canvas"), tex: gl.createTexture(), dirty: false };
      [this.hud.canvas.width, this.hud.canvas.height] = HUD_PX;
      this.connect(url);
    }

    // Called with each status the pose WebSocket brings (5 Hz).
    status(s) {
      const lines = hudLines(s);
      if (lines.join("\n") === hudState.lines.join("\n")) return;
      hudState.lines = lines;
      hudState.updates++;
      const ctx = this.hud.canvas.getContext("2d");
      ctx.fillStyle = "rgb(20, 20, 20)";  // opaque: nothing of the last text shows through
      ctx.fillRect(0, 0, HUD_PX[0], HUD_PX[1]);
      ctx.textBaseline = "top";
      lines.forEach((line, i) => {
        let size = 34;  // shrink a long line to fit rather than cut it off
        ctx.font = `bold ${size}px sans-serif`;
        while (size > 16 && ctx.measureText(line).width > HUD_PX[0] - 32) {
          size -= 2;
          ctx.font = `bold ${size}px sans-serif`;
        }
        ctx.fillStyle = i === 0 && s.recording ? "#ff4040" :
          (i === 1 && s.engaged ? "#40ff70" : "#f0f0f0");
        ctx.fillText(line, 16, 12 + i * 48);
      });
      this.hud.dirty = true;
    }

    connect(url) {
      const ws = this.ws = new WebSocket(url);
      ws.binaryType = "arraybuffer";
      ws.onmessage = (ev) => this.onFrames(ev.data).catch(() => { state.errors++; });
      ws.onclose = () => setTimeout(() => this.connect(url), 1000);
    }

    async onFrames(buffer) {
      const view = new DataView(buffer);
      const headLen = view.getUint32(0);
      const head = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, headLen)));
      let offset = 4 + headLen;
      const bitmaps = [];
      for (const [name, n, w, h] of head.cameras) {
        const blob = new Blob([new Uint8Array(buffer, offset, n)], { type: "image/jpeg" });
        offset += n;
        bitmaps.push([name, await createImageBitmap(blob), w, h]);
      }
      const gl = this.gl;
      for (const [name, bitmap, w, h] of bitmaps) {
        let t = this.textures[name];
        if (!t) {
          t = this.textures[name] = { tex: gl.createTexture(), w, h };
          this.order.push(name);
        }
        gl.bindTexture(gl.TEXTURE_2D, t.tex);
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, bitmap);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
        t.w = w; t.h = h;
        state.sizes[name] = [bitmap.width, bitmap.height];
        bitmap.close();
      }
      state.received++;
      this.pending = head.id;
    }

    // The left controller: X toggles the panels, the trigger re-places them. The right
    // controller's ray on the front panel, trigger pulled with the grip released (the
    // clutch off), points at a detection: `onPoint(x, y)` (fractions of the image).
    input(session, frame, space) {
      for (const source of session.inputSources) {
        if (!source.gamepad) continue;
        const b = source.gamepad.buttons;
        const pressed = (i) => !!(b[i] && b[i].value > 0.5);
        if (source.handedness === "left") {
          const x = pressed(4), trigger = pressed(0);
          if (x && !this.buttons.x) state.visible = !state.visible;
          if (trigger && !this.buttons.trigger) this.anchor = null;
          this.buttons.x = x; this.buttons.trigger = trigger;
        } else if (source.handedness === "right" && source.targetRaySpace) {
          const pose = frame.getPose(source.targetRaySpace, space);
          const hit = pose ? this.hit(pose.transform) : null;
          state.pointing = hit;
          const pull = pressed(0) && !pressed(1);
          if (pull && !this.buttons.point && hit && state.visible && this.onPoint) {
            state.points = (state.points || 0) + 1;
            this.onPoint(hit[0], hit[1]);
          }
          this.buttons.point = pull;
        }
      }
    }

    // The front panel's centre, row axis and half sizes in the XR space.
    panel(name) {
      const a = this.anchor, t = this.textures[name];
      if (!a || !t) return null;
      const n = this.order.length, i = this.order.indexOf(name);
      const total = n * PANEL_W + (n - 1) * GAP;
      const off = -total / 2 + PANEL_W / 2 + i * (PANEL_W + GAP);
      const right = [Math.cos(a.yaw), 0, -Math.sin(a.yaw)];
      return { c: [a.x + right[0] * off, a.y, a.z + right[2] * off], right,
               normal: [Math.sin(a.yaw), 0, Math.cos(a.yaw)],
               hw: PANEL_W / 2, hh: PANEL_W / 2 * t.h / t.w };
    }

    // A world point of the front panel at image fractions (x, y) (tests aim with it).
    panelPoint(x, y) {
      const p = this.panel("front");
      if (!p) return null;
      const sx = (2 * x - 1) * p.hw, sy = (1 - 2 * y) * p.hh;
      return [p.c[0] + p.right[0] * sx, p.c[1] + sy, p.c[2] + p.right[2] * sx];
    }

    // Where a ray (an XRRigidTransform looking along its -z) meets the front panel, as
    // image fractions [x, y], or null.
    hit(transform) {
      const p = this.panel("front");
      if (!p) return null;
      const o = transform.position, q = transform.orientation;
      // -z rotated by q.
      const d = [-2 * (q.x * q.z + q.w * q.y), -2 * (q.y * q.z - q.w * q.x),
                 -(1 - 2 * (q.x * q.x + q.y * q.y))];
      state.ray = { o: [o.x, o.y, o.z], d };
      const dn = d[0] * p.normal[0] + d[1] * p.normal[1] + d[2] * p.normal[2];
      if (Math.abs(dn) < 1e-6) return null;
      const w = [p.c[0] - o.x, p.c[1] - o.y, p.c[2] - o.z];
      const t = (w[0] * p.normal[0] + w[1] * p.normal[1] + w[2] * p.normal[2]) / dn;
      if (t <= 0) return null;
      const h = [o.x + t * d[0] - p.c[0], o.y + t * d[1] - p.c[1], o.z + t * d[2] - p.c[2]];
      const sx = (h[0] * p.right[0] + h[2] * p.right[2]) / p.hw, sy = h[1] / p.hh;
      if (Math.abs(sx) > 1 || Math.abs(sy) > 1) return null;
      return [(sx + 1) / 2, (1 - sy) / 2];
    }

    place(viewerTransform) {
      const p = viewerTransform.position, q = viewerTransform.orientation;
      // Heading only: forward (-z) turned by the head's yaw.
      const yaw = Math.atan2(2 * (q.w * q.y + q.x * q.z), 1 - 2 * (q.y * q.y + q.x * q.x));
      this.anchor = { x: p.x - Math.sin(yaw) * DISTANCE, y: p.y - DROP,
                      z: p.z - Math.cos(yaw) * DISTANCE, yaw };
    }

    draw(viewer, layer) {
      const gl = this.gl;
      if (!this.anchor) this.place(viewer.transform);
      if (this.hud.dirty) {
        gl.bindTexture(gl.TEXTURE_2D, this.hud.tex);
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA, gl.RGBA, gl.UNSIGNED_BYTE, this.hud.canvas);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
        this.hud.dirty = false;
        this.hud.ready = true;
      }
      if (state.visible && (this.order.length || this.hud.ready)) {
        gl.useProgram(this.program);
        gl.bindVertexArray(this.vao);
        gl.enable(gl.DEPTH_TEST);
        const a = this.anchor, n = this.order.length;
        const total = n * PANEL_W + (n - 1) * GAP;
        for (const view of viewer.views) {
          const vp = layer.getViewport(view);
          gl.viewport(vp.x, vp.y, vp.width, vp.height);
          gl.uniformMatrix4fv(gl.getUniformLocation(this.program, "u_proj"), false, view.projectionMatrix);
          gl.uniformMatrix4fv(gl.getUniformLocation(this.program, "u_view"), false, view.transform.inverse.matrix);
          this.order.forEach((name, i) => {
            const t = this.textures[name];
            const off = -total / 2 + PANEL_W / 2 + i * (PANEL_W + GAP);  // along the panel row
            const x = a.x + Math.cos(a.yaw) * off, z = a.z - Math.sin(a.yaw) * off;
            const half = PANEL_W / 2;
            gl.uniformMatrix4fv(gl.getUniformLocation(this.program, "u_model"), false,
              modelMatrix(x, a.y, z, a.yaw, half, half * t.h / t.w));
            gl.activeTexture(gl.TEXTURE0);
            gl.bindTexture(gl.TEXTURE_2D, t.tex);
            gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
          });
          if (this.hud.ready) {  // the status board, centred above the panels
            const panelH = this.order.length ?
              Math.max(...this.order.map((n) => PANEL_W * this.textures[n].h / this.textures[n].w)) : 0;
            const hudH = HUD_W * HUD_PX[1] / HUD_PX[0];
            gl.uniformMatrix4fv(gl.getUniformLocation(this.program, "u_model"), false,
              modelMatrix(a.x, a.y + panelH / 2 + GAP + hudH / 2, a.z, a.yaw, HUD_W / 2, hudH / 2));
            gl.activeTexture(gl.TEXTURE0);
            gl.bindTexture(gl.TEXTURE_2D, this.hud.tex);
            gl.drawArrays(gl.TRIANGLE_STRIP, 0, 4);
          }
        }
        gl.bindVertexArray(null);
      }
      if (this.pending) {  // drawn (or hidden on purpose): the next frame set may come
        if (state.visible) state.drawn++;
        state.lastId = this.pending;
        if (this.ws.readyState === WebSocket.OPEN) {
          this.ws.send(JSON.stringify({ type: "drawn", id: this.pending }));
        }
        this.pending = 0;
      }
    }
  };
})();
