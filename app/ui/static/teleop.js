/* The teleop page: hold-to-drive over the app's own websocket (/teleop/ws).
 *
 * While a key, the touch joystick or the gamepad's stick (with the deadman held) is held,
 * the page sends {"type": "drive", forward, turn} 20 times a second (never relying on key
 * auto-repeat); letting go sends {"type": "release"} at once, and so do losing focus, a
 * hidden tab, the page going away or the gamepad vanishing. A closed websocket stops the
 * pair on the server. After any of these, a key or the deadman must be pressed again before
 * anything moves. The server checks everything (app/ui/teleop_protocol.py); this page only
 * shows what the server says, as text (textContent), never as HTML.
 */
"use strict";
(function () {
  const SEND_MS = 50; // 20 Hz while something is held
  const DEADZONE = 0.1; // of the stick's travel
  const PAD = { deadman: 4, stop: 1, cycle: 3, manual: 9 }; // standard mapping: LB, B, Y, Start
  const KEYS = {
    KeyW: [1, 0], ArrowUp: [1, 0], KeyS: [-1, 0], ArrowDown: [-1, 0],
    KeyA: [0, 1], ArrowLeft: [0, 1], KeyD: [0, -1], ArrowRight: [0, -1],
    KeyQ: [1, 0.6], KeyE: [1, -0.6],
  };
  const $ = (id) => document.getElementById(id);

  const held = new Set(); // drive keys down now (fresh presses only)
  let touch = null; // [forward, turn] while the joystick is held
  let touchId = null;
  const pad = { id: "", f: 0, t: 0, on: false, deadman: false, latched: true, prev: {} };
  let ws = null;
  let state = null;
  let engaged = false; // the last thing sent was a drive
  let retry = 500;
  const stats = { ticks: 0, drives: 0, releases: 0 };
  window.teleop = {
    stats,
    get state() { return state; },
    get engaged() { return engaged; },
    get open() { return ws !== null && ws.readyState === WebSocket.OPEN; },
  };

  const num = (v) => (typeof v === "number" && Number.isFinite(v) ? v : 0);
  const clamp1 = (v) => Math.max(-1, Math.min(1, num(v)));
  const round3 = (v) => Math.round(v * 1000) / 1000;

  function deadzone(f, t) {
    const m = Math.hypot(f, t);
    if (m < DEADZONE) return [0, 0];
    const k = (Math.min(m, 1) - DEADZONE) / (1 - DEADZONE) / m;
    return [f * k, t * k];
  }

  function send(msg) {
    if (ws === null || ws.readyState !== WebSocket.OPEN) return false;
    ws.send(JSON.stringify(msg));
    return true;
  }

  function setText(id, text) {
    const el = $(id);
    if (el.textContent !== text) el.textContent = text;
  }

  let noteAt = 0;
  function note(text) { noteAt = Date.now(); setText("note", text); }

  // ------------------------------------------------------------------ what is held
  function wanted() {
    let f = 0, t = 0;
    for (const code of held) { f += KEYS[code][0]; t += KEYS[code][1]; }
    if (touch !== null) { f += touch[0]; t += touch[1]; }
    if (pad.on) { f += pad.f; t += pad.t; }
    f = round3(clamp1(f)); t = round3(clamp1(t));
    return [f, t, f !== 0 || t !== 0];
  }

  function release() {
    if (engaged) {
      send({ type: "release" });
      stats.releases++;
    }
    engaged = false;
  }

  function tick() {
    stats.ticks++;
    pollPad();
    const [f, t, on] = wanted();
    if (on && send({ type: "drive", forward: f, turn: t })) {
      engaged = true;
      stats.drives++;
      setText("sent", `${f.toFixed(2)}, ${t.toFixed(2)}`);
    } else {
      release();
      setText("sent", "0.00, 0.00");
    }
    render();
  }

  function letGo() { // focus lost, tab hidden, STOP, connection lost: nothing stays held
    held.clear();
    endTouch();
    pad.latched = true;
    pad.on = false;
    release();
    render();
  }

  function stop() {
    letGo();
    send({ type: "stop" });
  }

  function cycleFollower() {
    if (state === null) return;
    const modes = state.follower_modes || [];
    const i = modes.indexOf(state.follower_mode);
    if (modes.length) send({ type: "follower", mode: modes[(i + 1) % modes.length] });
  }

  // ------------------------------------------------------------------ keyboard
  const isDriveKey = (e) => Object.prototype.hasOwnProperty.call(KEYS, e.code);
  window.addEventListener("keydown", (e) => {
    if (e.code === "Space") {
      e.preventDefault();
      if (!e.repeat) stop();
      return;
    }
    if (!isDriveKey(e)) return;
    e.preventDefault(); // arrows must not scroll or move focus
    if (e.repeat || e.ctrlKey || e.metaKey || e.altKey || held.has(e.code)) return;
    held.add(e.code);
    tick();
  });
  window.addEventListener("keyup", (e) => {
    if (e.code === "Space") { e.preventDefault(); return; }
    if (!isDriveKey(e)) return;
    e.preventDefault();
    if (held.delete(e.code)) tick();
  });
  window.addEventListener("blur", letGo);
  window.addEventListener("pagehide", letGo);
  document.addEventListener("visibilitychange", () => { if (document.hidden) letGo(); });

  // ------------------------------------------------------------------ touch joystick
  const stickEl = $("stick");
  const knob = $("knob");

  function stickAt(e) {
    const r = stickEl.getBoundingClientRect();
    const radius = r.width / 2;
    let dx = (e.clientX - (r.left + radius)) / radius;
    let dy = (e.clientY - (r.top + r.height / 2)) / radius;
    const m = Math.hypot(dx, dy);
    if (m > 1) { dx /= m; dy /= m; }
    knob.style.transform = `translate(${dx * radius * 0.7}px, ${dy * radius * 0.7}px)`;
    touch = deadzone(-dy, -dx); // up: forward; left: turn left
  }

  function endTouch() {
    touch = null;
    touchId = null;
    knob.style.transform = "";
  }

  stickEl.addEventListener("pointerdown", (e) => {
    if (touchId !== null) return;
    e.preventDefault();
    touchId = e.pointerId;
    stickEl.setPointerCapture(e.pointerId);
    stickAt(e);
    tick();
  });
  stickEl.addEventListener("pointermove", (e) => { if (e.pointerId === touchId) stickAt(e); });
  for (const type of ["pointerup", "pointercancel", "lostpointercapture"]) {
    stickEl.addEventListener(type, (e) => {
      if (e.pointerId !== touchId) return;
      endTouch();
      tick();
    });
  }

  // ------------------------------------------------------------------ gamepad
  function firstPad() {
    if (typeof navigator.getGamepads !== "function") return null;
    try {
      for (const p of navigator.getGamepads() || []) if (p && p.connected) return p;
    } catch (err) { /* not allowed here */ }
    return null;
  }

  function pollPad() {
    const gp = firstPad();
    if (gp === null) {
      pad.id = ""; pad.on = false; pad.deadman = false; pad.latched = true; pad.prev = {};
      return;
    }
    const down = (i) => {
      const b = gp.buttons ? gp.buttons[i] : null;
      return !!b && (b.pressed === true || num(b.value) > 0.5);
    };
    const fresh = pad.id === "";
    pad.id = String(gp.id || "gamepad").slice(0, 60);
    const edges = { stop, cycle: cycleFollower, manual: () => send({ type: "mode", mode: "manual" }) };
    for (const name of Object.keys(edges)) {
      const now = down(PAD[name]);
      if (now && !pad.prev[name] && !fresh) edges[name]();
      pad.prev[name] = now;
    }
    pad.deadman = down(PAD.deadman);
    if (!pad.deadman) pad.latched = false; // let go: the next press counts
    const axes = gp.axes || [];
    [pad.f, pad.t] = deadzone(clamp1(-num(axes[1])), clamp1(-num(axes[0])));
    pad.on = pad.deadman && !pad.latched && (pad.f !== 0 || pad.t !== 0);
  }

  // ------------------------------------------------------------------ buttons
  $("take").addEventListener("click", () => send({ type: "take" }));
  $("manual").addEventListener("click", () => send({ type: "mode", mode: "manual" }));
  $("stop").addEventListener("click", stop);
  $("cycle").addEventListener("click", cycleFollower);

  // ------------------------------------------------------------------ what the page shows
  function lockText(s) {
    if (s === null) return ["Not connected: reconnecting... (open this page from the app's link)", "off"];
    if (s.control) return [`You have control (${s.you}).`, "you"];
    if (s.role !== "driver") return ["Watching: this is a view-only link, you cannot drive.", "off"];
    if (s.owner) return [`Watching: ${s.owner} has control. Press Take control to drive from here.`, "other"];
    return ["Watching: nobody has control. Press Take control to drive.", "other"];
  }

  function render() {
    const s = state;
    const [text, cls] = lockText(s);
    setText("status", text);
    $("status").className = cls;
    $("take").hidden = !(s && s.may_take);
    const mine = !!(s && s.control);
    let mode = "Mode: -";
    if (s) {
      mode = `Mode: ${s.mode_label}` + (s.running ? ", running" :
        `, paused${s.pause_reason ? ` (${s.pause_reason})` : ""}`);
      if (s.mode !== "manual") mode += ". The page drives in Manual mode only.";
      setText("limits", `${num(s.max_v).toFixed(2)} m/s, ${num(s.max_w).toFixed(2)} rad/s`);
      setText("twist", `${num(s.twist[0]).toFixed(2)} m/s, ${num(s.twist[1]).toFixed(2)} rad/s`);
      setText("simtime", `${num(s.time).toFixed(2)} s`);
      setText("follower", String(s.follower_mode));
    }
    setText("mode", mode);
    if (Date.now() - noteAt > 4000) setText("note", "");
    $("manual").hidden = !s || s.mode === "manual";
    $("manual").disabled = !mine;
    $("stop").disabled = !mine;
    $("cycle").disabled = !mine;
    stickEl.className = mine && s.mode === "manual" ? "" : "off";
    const parts = [...held].map((c) => c.replace(/^Key/, ""));
    if (touch !== null) parts.push("joystick");
    if (pad.on) parts.push("gamepad");
    setText("held", parts.length ? parts.join(" + ") : "nothing");
    let padText = "none (press a button on it)";
    if (typeof navigator.getGamepads !== "function") {
      padText = "not offered here (some browsers offer gamepads to https or localhost pages only)";
    } else if (pad.id) {
      padText = `${pad.id}: ` + (pad.deadman && !pad.latched ? "LB held, driving with the left stick"
        : pad.deadman ? "let go of LB and press it again" : "hold LB to drive");
    }
    setText("pad", padText);
  }

  // ------------------------------------------------------------------ connection
  function connect() {
    const scheme = location.protocol === "https:" ? "wss://" : "ws://";
    const sock = new WebSocket(scheme + location.host + "/teleop/ws");
    ws = sock;
    sock.onopen = () => { retry = 500; note(""); };
    sock.onmessage = (ev) => {
      let m;
      try { m = JSON.parse(ev.data); } catch (err) { return; }
      if (m && m.type === "state") { state = m; render(); }
      else if (m && m.type === "error") note(String(m.text || ""));
    };
    sock.onclose = () => {
      if (ws !== sock) return;
      ws = null;
      state = null;
      letGo();
      setTimeout(connect, retry);
      retry = Math.min(retry * 2, 5000);
    };
  }

  window.addEventListener("gamepadconnected", tick);
  window.addEventListener("gamepaddisconnected", tick);
  render();
  connect();
  setInterval(tick, SEND_MS);
})();
