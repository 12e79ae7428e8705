// vnav ground station: the page's side of the WebSocket (see services/ground/src/server.rs).
// Plain JS, no build step. NED world: x north (drawn up), y east (drawn right).
'use strict';

const $ = (id) => document.getElementById(id);
const count = {};
function bump(name) { count[name] = (count[name] || 0) + 1; $('n-' + name).textContent = count[name]; }

const state = { vo: [], truth: [], plan: [], pose: null, obstacle: null, health: {}, healthAt: {}, dirty: true };
const MAX_TRACK = 20000;

// ------------------------------------------------------------------ cameras
const camImg = [$('cam-down'), $('cam-front')];
const camUrl = [null, null];
function onFrame(buf) {
  const b = new Uint8Array(buf);
  const cam = b[0];
  if (cam > 1) return;
  const url = URL.createObjectURL(new Blob([b.subarray(9)], { type: 'image/jpeg' }));
  const img = camImg[cam];
  const old = camUrl[cam];
  camUrl[cam] = url;
  img.onload = () => { if (old) URL.revokeObjectURL(old); if (cam === 1) drawOverlay(); };
  img.src = url;
  bump(cam === 0 ? 'frames-down' : 'frames-front');
}

// Obstacle overlay (Ch. 4): hulls of the previous and current frame, outer points and the
// four collision-free zones τ (Eq. 4.9), scaled from the detector's image to the shown one.
function drawOverlay() {
  const c = $('overlay'), img = camImg[1], o = state.obstacle;
  c.width = img.clientWidth; c.height = img.clientHeight;
  const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  if (!o || !o.w || !o.h) return;
  const sx = c.width / o.w, sy = c.height / o.h;
  if (o.detected) {
    g.fillStyle = 'rgba(60, 220, 60, 0.18)';
    const z = o.free_zones;
    g.fillRect(0, 0, z.left * sx, c.height);
    g.fillRect(c.width - z.right * sx, 0, z.right * sx, c.height);
    g.fillRect(0, 0, c.width, z.up * sy);
    g.fillRect(0, c.height - z.down * sy, c.width, z.down * sy);
  }
  const hull = (pts, colour) => {
    if (!pts || pts.length < 2) return;
    g.strokeStyle = colour; g.lineWidth = 2; g.beginPath();
    pts.forEach(([x, y], i) => (i ? g.lineTo(x * sx, y * sy) : g.moveTo(x * sx, y * sy)));
    g.closePath(); g.stroke();
  };
  hull(o.hull_previous, 'rgba(255, 220, 0, 0.8)');
  hull(o.hull_current, o.detected ? '#f33' : '#3cf');
  if (o.detected) {
    g.fillStyle = '#fff';
    for (const k of ['left', 'right', 'up', 'down']) {
      const [x, y] = o.outer[k];
      g.fillRect(x * sx - 3, y * sy - 3, 6, 6);
    }
  }
}

// --------------------------------------------------------------- trajectory
function pushTrack(t, p) {
  t.push(p);
  if (t.length > MAX_TRACK) t.splice(0, t.length - MAX_TRACK);
  state.dirty = true;
}
function drawTrajectory() {
  const c = $('traj'), g = c.getContext('2d');
  const W = (c.width = c.clientWidth), H = c.height;
  g.fillStyle = '#111'; g.fillRect(0, 0, W, H);
  const all = state.vo.concat(state.truth, state.plan);
  if (!all.length) return;
  let [n0, n1, e0, e1] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const p of all) { n0 = Math.min(n0, p[0]); n1 = Math.max(n1, p[0]); e0 = Math.min(e0, p[1]); e1 = Math.max(e1, p[1]); }
  const span = Math.max(n1 - n0, e1 - e0, 2) * 1.15;
  const s = Math.min(W, H) / span, cn = (n0 + n1) / 2, ce = (e0 + e1) / 2;
  const X = (p) => W / 2 + (p[1] - ce) * s, Y = (p) => H / 2 - (p[0] - cn) * s;
  // 1 m grid
  g.strokeStyle = '#262626'; g.lineWidth = 1;
  for (let e = Math.floor(ce - W / 2 / s); e <= ce + W / 2 / s; e++) { g.beginPath(); g.moveTo(X([0, e]), 0); g.lineTo(X([0, e]), H); g.stroke(); }
  for (let n = Math.floor(cn - H / 2 / s); n <= cn + H / 2 / s; n++) { g.beginPath(); g.moveTo(0, Y([n, 0])); g.lineTo(W, Y([n, 0])); g.stroke(); }
  const line = (pts, colour, dash) => {
    if (pts.length < 1) return;
    g.strokeStyle = colour; g.lineWidth = 2; g.setLineDash(dash || []); g.beginPath();
    pts.forEach((p, i) => (i ? g.lineTo(X(p), Y(p)) : g.moveTo(X(p), Y(p))));
    g.stroke(); g.setLineDash([]);
  };
  line(state.plan, '#59f', [6, 4]);
  g.fillStyle = '#59f';
  for (const p of state.plan) g.fillRect(X(p) - 3, Y(p) - 3, 6, 6);
  line(state.truth, '#5d5');
  line(state.vo, '#f55');
  if (state.pose) {
    const p = state.pose.p, yaw = state.pose.yaw;
    g.strokeStyle = '#fff'; g.beginPath(); g.arc(X(p), Y(p), 5, 0, 2 * Math.PI); g.stroke();
    g.beginPath(); g.moveTo(X(p), Y(p)); g.lineTo(X(p) + 14 * Math.sin(yaw), Y(p) - 14 * Math.cos(yaw)); g.stroke();
  }
  g.fillStyle = '#888'; g.fillText(`${(1).toFixed(0)} m grid`, 6, H - 6);
}
function frameLoop() {
  if (state.dirty) { state.dirty = false; drawTrajectory(); }
  requestAnimationFrame(frameLoop);
}

// ----------------------------------------------------------- health & link
function renderHealth() {
  const now = performance.now();
  const rows = Object.values(state.health).sort((a, b) => a.service.localeCompare(b.service)).map((h) => {
    const age = (now - (state.healthAt[h.service] || now)) / 1000;
    const cls = age > 3 ? 'bad' : h.state === 'Running' ? 'good' : 'warn';
    const err = h.last_error ? ` title="${String(h.last_error).replace(/"/g, '&quot;')}"` : '';
    return `<tr data-service="${h.service}"${err}><td>${h.service}</td><td class="${cls}">${age > 3 ? 'silent' : h.state}</td>` +
      `<td>${h.loop_hz}</td><td class="${h.restarts ? 'warn' : ''}">${h.restarts}</td><td>${h.dropped}</td><td>${age.toFixed(1)} s</td></tr>`;
  });
  $('health').innerHTML = rows.join('');
  $('n-services').textContent = rows.length;
}
function renderLink(topics) {
  $('link').innerHTML = Object.entries(topics).filter(([, r]) => r).sort().map(([t, r]) => {
    const cls = r.age_ms == null || r.age_ms > 2000 ? 'bad' : '';
    return `<tr data-topic="${t}"><td>${t}</td><td>${r.rate_hz}</td><td>${r.kbit_s}</td><td class="${cls}">${r.age_ms ?? '-'}</td><td>${r.dropped}</td></tr>`;
  }).join('');
}

// --------------------------------------------------------------- messages
function onEvent(m) {
  switch (m.type) {
    case 'snapshot':
      $('vehicle-name').textContent = m.vehicle;
      state.vo = m.tracks.vo; state.truth = m.tracks.truth;
      Object.assign(state.health, m.health);
      for (const s of Object.keys(m.health)) state.healthAt[s] = performance.now();
      for (const ev of Object.values(m.last || {})) if (ev && ev.type !== 'pose' && ev.type !== 'truth') onEvent(ev);
      if (m.last && m.last.pose) state.pose = m.last.pose;
      renderLink(m.link || {});
      renderHealth();
      fillMaps(m.maps || []);
      state.dirty = true;
      break;
    case 'vehicle':
      $('vehicle').innerHTML = `<span id="vehicle-armed" class="${m.armed ? 'warn' : ''}">${m.armed ? 'ARMED' : 'disarmed'}</span> · ` +
        `<span id="vehicle-landed">${m.landed ? 'landed' : 'airborne'}</span> · mode <span id="vehicle-mode">${m.mode}</span> · ` +
        `alt <span id="vehicle-alt">${m.altitude_m == null ? '-' : m.altitude_m.toFixed(2)}</span> m · ` +
        `autopilot ${m.connected ? '<span class="good">connected</span>' : '<span class="bad">lost</span>'} · ${m.battery_v} V`;
      break;
    case 'pose':
      state.pose = m; pushTrack(state.vo, m.p); bump('poses');
      $('pose-text').innerHTML = `VO ${m.status}: (${m.p.map((v) => v.toFixed(2)).join(', ')}) m, ψ ${(m.yaw * 180 / Math.PI).toFixed(1)}°, ` +
        `inliers ${m.inliers}, matches ${m.matches}, ${m.ms} ms`;
      break;
    case 'truth': pushTrack(state.truth, m.p); bump('truth'); break;
    case 'plan':
      state.plan = m.waypoints; state.dirty = true; bump('plans');
      break;
    case 'obstacle':
      state.obstacle = m; bump('obstacles'); drawOverlay();
      $('obstacle-text').innerHTML = m.cannot_see ? '<span class="warn">cannot see (too few keypoints)</span>' :
        m.detected ? `<span class="bad">OBSTACLE${m.very_close ? ' very close' : ''}</span> ratio(mkp) ${m.ratio_mkp}, ratio(C) ${m.ratio_c}; free L ${m.free_zones.left.toFixed(0)} R ${m.free_zones.right.toFixed(0)} U ${m.free_zones.up.toFixed(0)} D ${m.free_zones.down.toFixed(0)} px`
          : `clear (ratio(mkp) ${m.ratio_mkp}, ratio(C) ${m.ratio_c})`;
      break;
    case 'command':
      $('command-text').textContent = `controller ${m.mode}, waypoint ${m.waypoint}, roll ${m.nav.roll.toFixed(3)} pitch ${m.nav.pitch.toFixed(3)} climb ${m.nav.climb_rate.toFixed(2)}`;
      break;
    case 'health':
      state.health[m.service] = m; state.healthAt[m.service] = performance.now(); bump('health'); renderHealth();
      break;
    case 'link': renderLink(m.topics); break;
    case 'result': {
      const r = $('result');
      r.className = m.ok ? 'ok' : 'error';
      r.textContent = (m.ok ? '' : 'refused: ') + m.message;
      r.dataset.op = m.op;
      r.dataset.n = String(Number(r.dataset.n || 0) + 1);
      break;
    }
  }
}

// ----------------------------------------------------------------- control
let ws = null;
function send(req) {
  if (!ws || ws.readyState !== WebSocket.OPEN) { onEvent({ type: 'result', ok: false, op: req.op, message: 'not connected to the ground station' }); return; }
  ws.send(JSON.stringify(req));
}
function num(id) { const v = $(id).value.trim(); return v === '' ? null : Number(v); }
function fillMaps(maps) {
  const sel = $('map-select');
  if (sel.options.length) return;
  for (const m of maps) { const o = document.createElement('option'); o.value = o.textContent = m; sel.appendChild(o); }
}
$('load-map').onclick = () => {
  const sn = num('start-n'), se = num('start-e');
  const start = sn === null && se === null ? null : [sn, se];
  const yaml = $('map-yaml').value.trim() || $('map-select').value;
  send({ op: 'load_map', yaml, start, goal: [num('goal-n'), num('goal-e')], altitude_m: num('altitude') });
};
$('mission-file').onchange = async (e) => { const f = e.target.files[0]; if (f) $('mission-text').value = await f.text(); };
$('load-mission').onclick = () => send({ op: 'load_mission', text: $('mission-text').value });
for (const a of ['start', 'pause', 'resume', 'land', 'abort']) $('btn-' + a).onclick = () => send({ op: 'command', action: a });

// --------------------------------------------------------------- connection
function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => { $('ws-state').textContent = 'connected'; $('ws-state').className = 'good'; };
  ws.onclose = () => { $('ws-state').textContent = 'reconnecting'; $('ws-state').className = 'bad'; setTimeout(connect, 1000); };
  ws.onmessage = (e) => {
    if (typeof e.data === 'string') {
      let m;
      try { m = JSON.parse(e.data); } catch { return; }
      onEvent(m);
    } else onFrame(e.data);
  };
}
setInterval(renderHealth, 1000);
connect();
frameLoop();
