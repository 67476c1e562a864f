// Ward operator dashboard: login, live view over the WebSocket, driving
// through the REST API. No framework; uPlot draws the plots.
'use strict';

const $ = (id) => document.getElementById(id);
const WINDOW_S = 60;          // seconds of history in the live plots
const KEY_STEP_MPS = 0.05;    // arrow-key speed step

let me = null;                // {user, role, driver, robot, site}
let mapInfo = null, mapImg = null;
let ws = null, wsRetry = null;
let lastTick = null, lastSlow = null;
// The robot the Drive card drives: null is this gateway's own; another is
// driven through its own gateway (`?robot=`), which holds its lease.
let target = null;
let targetDriver = null;
let speedPlot = null, delayPlot = null, trainPlot = null;
let policySeen; // undefined until the first slow frame, so the first one fetches the curve
let rolloutSeen; // the newest rollout step shown, as `step@t_s`
let dirty = false;
let auditTimer = null;
const buf = { t: [], v: [], vt: [], vr: [], vc: [], vp: [], up: [], down: [] };
// Counters the browser test reads (frames received, plot redraws).
window.wardStats = { ticks: 0, renders: 0 };

async function api(method, path, body) {
  const opt = { method, headers: {}, credentials: 'same-origin' };
  if (body !== undefined) {
    opt.headers['Content-Type'] = 'application/json';
    opt.body = JSON.stringify(body);
  }
  const r = await fetch(path, opt);
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (_) { data = text; }
  if (!r.ok) {
    const e = new Error((data && data.error) || r.statusText);
    e.status = r.status; e.code = data && data.code;
    throw e;
  }
  return data;
}

function toast(msg) {
  const t = $('toast');
  t.textContent = msg;
  t.classList.remove('hidden');
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => t.classList.add('hidden'), 5000);
}

const fmt = (x, d = 2) => {
  if (x === null || x === undefined || !isFinite(x)) return '—';
  const t = Number(x).toFixed(d);
  return Number(t) === 0 ? (0).toFixed(d) : t; // no "-0.00"
};

// ---------- login ----------

function showLogin(msg) {
  me = null;
  if (ws) { ws.onclose = null; ws.close(); ws = null; }
  clearInterval(auditTimer);
  $('dash-view').classList.add('hidden');
  $('login-view').classList.remove('hidden');
  $('login-form').classList.remove('hidden');
  $('password-form').classList.add('hidden');
  $('logout').classList.add('hidden');
  $('whoami').textContent = '';
  $('login-error').textContent = msg || '';
  setConn(false);
}

$('login-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  $('login-error').textContent = '';
  try {
    me = await api('POST', '/api/v1/login', { username: $('username').value, password: $('password').value });
    $('password').value = '';
    if (me.must_change_password) showPasswordForm(); else await showDash();
  } catch (e) {
    $('login-error').textContent = e.message;
  }
});

// A password given to the user (the first admin's) must be replaced first.
function showPasswordForm() {
  $('login-form').classList.add('hidden');
  $('password-form').classList.remove('hidden');
  $('logout').classList.remove('hidden');
  $('whoami').textContent = `${me.user} (${me.role})`;
  $('pw-error').textContent = '';
}

$('password-form').addEventListener('submit', async (ev) => {
  ev.preventDefault();
  $('pw-error').textContent = '';
  if ($('pw-new').value !== $('pw-again').value) {
    $('pw-error').textContent = 'The two new passwords differ.';
    return;
  }
  try {
    me = await api('POST', '/api/v1/password', { current: $('pw-current').value, new: $('pw-new').value });
    for (const id of ['pw-current', 'pw-new', 'pw-again']) $(id).value = '';
    toast('Password changed.');
    await showDash();
  } catch (e) {
    $('pw-error').textContent = e.message;
  }
});

$('logout').addEventListener('click', async () => {
  try { await api('POST', '/api/v1/logout'); } catch (_) { /* session already gone */ }
  showLogin('Logged out.');
});

// ---------- dashboard ----------

async function showDash() {
  $('login-view').classList.add('hidden');
  $('dash-view').classList.remove('hidden');
  $('logout').classList.remove('hidden');
  $('whoami').textContent = `${me.user} (${me.role})`;
  $('robot-name').textContent = `— robot ${me.robot} @ ${me.site}`;
  if (!mapInfo) {
    mapInfo = await api('GET', '/api/v1/map');
    mapImg = new Image();
    mapImg.onload = () => { dirty = true; requestAnimationFrame(render); };
    mapImg.src = mapInfo.image;
    const c = $('map');
    c.height = Math.round(c.width * mapInfo.height_m / mapInfo.width_m);
  }
  if (!speedPlot) makePlots();
  updateControls();
  connect();
  if (me.role !== 'viewer') {
    refreshAudit();
    auditTimer = setInterval(refreshAudit, 2000);
  } else {
    $('audit').closest('section').classList.add('hidden');
  }
}

function setConn(on) {
  const p = $('conn');
  p.textContent = on ? 'live' : 'offline';
  p.className = 'pill ' + (on ? 'on' : 'off');
}

function connect() {
  if (ws) return;
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  ws = new WebSocket(`${proto}://${location.host}/api/v1/ws`);
  ws.onopen = () => setConn(true);
  ws.onmessage = (ev) => {
    const f = JSON.parse(ev.data);
    if (f.type === 'tick') onTick(f);
    else if (f.type === 'slow') onSlow(f);
  };
  ws.onclose = (ev) => {
    ws = null;
    setConn(false);
    if (ev.code === 4401) { showLogin('Your session ended; log in again.'); return; }
    if (me) { clearTimeout(wsRetry); wsRetry = setTimeout(connect, 1000); }
  };
}

function plotOpts(el, series, extra) {
  return Object.assign({
    width: Math.max(200, el.clientWidth),
    height: 170,
    scales: { x: { time: false } },
    series: [{ label: 't (s)' }].concat(series.map((x) => Object.assign({ points: { show: false } }, x))),
    axes: [{ label: 'Ward time, s' }, {}],
    legend: { show: true, live: false },
    cursor: { drag: { x: false, y: false } },
  }, extra || {});
}

function makePlots() {
  const se = $('speed-plot');
  speedPlot = new uPlot(plotOpts(se, [
    { label: 'v', stroke: '#1f6feb', width: 2 },
    { label: 'v_target', stroke: '#8250df', width: 1 },
    { label: 'v_ref (operator)', stroke: '#e8590c', width: 2 },
    { label: 'cmd at robot', stroke: '#d6336c', width: 1, dash: [2, 3] },
    { label: 'v_plan', stroke: '#2f9e44', width: 1, dash: [6, 4] },
  ], { scales: { x: { time: false }, y: { range: [0, 1.2] } } }), [[], [], [], [], [], []], se);
  const de = $('delay-plot');
  delayPlot = new uPlot(plotOpts(de, [
    { label: 'uplink (command → robot)', stroke: '#c62828', width: 2 },
    { label: 'downlink (robot → here)', stroke: '#1971c2', width: 2 },
  ]), [[], [], []], de);
  const te = $('train-plot');
  trainPlot = new uPlot(plotOpts(te, [
    { label: 'avg reward', stroke: '#2f9e44', width: 2, scale: 'r' },
    { label: 'avg Q', stroke: '#8250df', width: 1, scale: 'q' },
  ], {
    axes: [{ label: 'policy version' }, { scale: 'r', label: 'reward' }, { scale: 'q', side: 1, grid: { show: false } }],
    scales: { x: { time: false }, r: {}, q: {} },
  }), [[], [], []], te);
  const ro = new ResizeObserver(() => {
    for (const [p, el] of [[speedPlot, se], [delayPlot, de], [trainPlot, te]]) {
      p.setSize({ width: Math.max(200, el.clientWidth), height: 170 });
    }
  });
  [se, de, te].forEach((el) => ro.observe(el));
}

function onTick(f) {
  lastTick = f;
  window.wardStats.ticks += 1;
  buf.t.push(f.t_s);
  buf.v.push(f.v_mps);
  buf.vt.push(f.v_target_mps);
  buf.vr.push(f.v_ref_mps);
  buf.vc.push(f.robot_cmd_v_mps);
  buf.vp.push(f.v_plan_mps);
  buf.up.push(f.uplink_delay_s);
  buf.down.push(f.downlink_delay_s);
  while (buf.t.length && buf.t[0] < f.t_s - WINDOW_S) {
    for (const k in buf) buf[k].shift();
  }
  if (!dirty) { dirty = true; requestAnimationFrame(render); }
}

function render() {
  dirty = false;
  drawMap();
  const f = lastTick;
  if (!f) return;
  window.wardStats.renders += 1;
  speedPlot.setData([buf.t, buf.v, buf.vt, buf.vr, buf.vc, buf.vp]);
  delayPlot.setData([buf.t, buf.up, buf.down]);
  $('v').textContent = `${fmt(f.v_mps)} m/s`;
  $('vref').textContent = f.v_ref_now_mps === null ? '—'
    : `${fmt(f.v_ref_now_mps)} m/s by ${f.v_ref_by} (at robot time: ${fmt(f.v_ref_mps)})`;
  $('vtarget').textContent = `${fmt(f.v_target_mps)} m/s`;
  $('vplan').textContent = `${fmt(f.v_plan_mps)} m/s`;
  $('robot-cmd').textContent = f.robot_cmd_v_mps === null ? 'none yet'
    : `${fmt(f.robot_cmd_v_mps)} m/s, ${fmt(f.robot_cmd_age_s, 1)} s old`;
  $('pose').textContent = `(${fmt(f.pose.x_m, 1)}, ${fmt(f.pose.y_m, 1)}) m, ${fmt(f.pose.theta_rad * 180 / Math.PI, 0)}°`;
  $('controller').textContent = `${f.controller} / ${f.mode}`;
  $('goal').textContent = `${f.goal.toUpperCase()} — ${fmt(f.route_s_m, 0)} of ${fmt(f.route_len_m, 0)} m`;
  $('safety').textContent = f.safety;
  $('delays').textContent = `${fmt(f.uplink_delay_s, 1)} s / ${fmt(f.downlink_delay_s, 1)} s`;
  $('policy').textContent = f.policy_version === null ? 'none in use' : `v${f.policy_version}`;
  $('estop-banner').classList.toggle('hidden', !f.estop);
  for (const b of document.querySelectorAll('[data-mode]')) b.classList.toggle('active', b.dataset.mode === f.mode);
  for (const b of document.querySelectorAll('[data-goal]')) b.classList.toggle('active', b.dataset.goal === f.goal);
}

// ---------- the map ----------

function drawMap() {
  const c = $('map');
  const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  if (!mapInfo) return;
  const s = c.width / mapInfo.width_m;
  const X = (x) => (x - mapInfo.origin_m[0]) * s;
  const Y = (y) => c.height - (y - mapInfo.origin_m[1]) * s;
  if (mapImg && mapImg.complete && mapImg.naturalWidth) g.drawImage(mapImg, 0, 0, c.width, c.height);
  const L = mapInfo.layout;
  // Zones, faintly, with names.
  g.font = `${Math.max(10, 0.9 * s)}px system-ui, sans-serif`;
  for (const z of L.zones) {
    if (z.kind === 'doorway') continue;
    g.fillStyle = 'rgba(90,110,140,0.55)';
    g.fillText(z.name.replace(/_/g, ' '), X(z.rect.min_m[0]) + 3, Y(z.rect.max_m[1]) + 12);
  }
  // Route.
  g.strokeStyle = 'rgba(31,111,235,0.45)';
  g.lineWidth = Math.max(2, 0.15 * s);
  g.beginPath();
  mapInfo.route_m.forEach((p, i) => (i ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1]))));
  g.stroke();
  const sensors = {};
  if (lastSlow) for (const r of lastSlow.sensors) sensors[r.sensor] = r;
  // Doors, coloured by their sensor.
  for (const d of L.doors) {
    const r = sensors[d.id];
    const open = r && r.value.type === 'door' ? r.value.open_frac : null;
    g.fillStyle = open === null ? '#868e96' : (open > 0.5 ? '#2f9e44' : '#c62828');
    g.globalAlpha = r && r.stale ? 0.4 : 0.85;
    g.fillRect(X(d.rect.min_m[0]), Y(d.rect.max_m[1]), (d.rect.max_m[0] - d.rect.min_m[0]) * s, (d.rect.max_m[1] - d.rect.min_m[1]) * s);
    g.globalAlpha = 1;
  }
  // Range beacons and what they see.
  for (const b of L.beacons) {
    const r = sensors[b.id];
    const range = r && r.value.type === 'range' ? r.value.range_m : null;
    g.fillStyle = '#7048e8';
    g.beginPath(); g.arc(X(b.pos_m[0]), Y(b.pos_m[1]), Math.max(3, 0.25 * s), 0, 2 * Math.PI); g.fill();
    if (range !== null) {
      g.strokeStyle = 'rgba(112,72,232,0.5)'; g.lineWidth = 2;
      g.beginPath(); g.moveTo(X(b.pos_m[0]), Y(b.pos_m[1]));
      g.lineTo(X(b.pos_m[0] + range * Math.cos(b.dir_rad)), Y(b.pos_m[1] + range * Math.sin(b.dir_rad)));
      g.stroke();
    }
  }
  // Ends of the route and the bed.
  const label = (p, text, color) => {
    g.fillStyle = color; g.font = `bold ${Math.max(12, 1.4 * s)}px system-ui, sans-serif`;
    g.fillText(text, X(p[0]) - 4, Y(p[1]) - 6);
  };
  label(L.start_a_m, 'A', '#14202e');
  label(L.goal_b_m, 'B', '#14202e');
  g.fillStyle = '#c62828';
  const bx = X(L.vitals_bed.pos_m[0]), by = Y(L.vitals_bed.pos_m[1]), k = Math.max(3, 0.3 * s);
  g.fillRect(bx - k, by - k / 3, 2 * k, 2 * k / 3); g.fillRect(bx - k / 3, by - k, 2 * k / 3, 2 * k);
  const f = lastTick;
  if (!f) return;
  // People (simulation truth, live).
  g.fillStyle = '#e8590c';
  for (const p of f.people) { g.beginPath(); g.arc(X(p[0]), Y(p[1]), Math.max(3, 0.25 * s), 0, 2 * Math.PI); g.fill(); }
  const rr = (L.robot_radius_m || 0.3) * s;
  const robot = (pose, ghost, color) => {
    const x = X(pose.x_m), y = Y(pose.y_m);
    color = color || '#1f6feb';
    g.lineWidth = 2;
    g.strokeStyle = color;
    g.setLineDash(ghost ? [4, 3] : []);
    g.beginPath(); g.arc(x, y, Math.max(5, rr), 0, 2 * Math.PI);
    if (!ghost) { g.fillStyle = 'rgba(31,111,235,0.85)'; g.fill(); }
    g.stroke();
    g.beginPath(); g.moveTo(x, y);
    g.lineTo(x + Math.cos(pose.theta_rad) * Math.max(12, 2.2 * rr), y - Math.sin(pose.theta_rad) * Math.max(12, 2.2 * rr));
    g.strokeStyle = ghost ? color : '#0b2e6b'; g.lineWidth = 3; g.stroke();
    g.setLineDash([]);
  };
  // The rest of the fleet, as their latest reports place them (once a second).
  if (lastSlow) {
    for (const r of lastSlow.fleet) {
      if (r.this_gateway) continue;
      robot(r.pose, true, r.estop ? '#c62828' : '#495057');
      g.fillStyle = '#343a40'; g.font = `${Math.max(10, 0.9 * s)}px system-ui, sans-serif`;
      g.fillText(r.robot, X(r.pose.x_m) + rr + 3, Y(r.pose.y_m) - rr);
    }
  }
  if (f.truth_pose) robot(f.truth_pose, true);
  // The predictive display: where the robot is now, by prediction from the late report.
  if (f.predicted_pose) robot(f.predicted_pose, true, '#2f9e44');
  robot(f.pose, false);
  const note = $('map-note');
  if (note) {
    const parts = [`robot as reported ${fmt(f.now_s === null ? null : f.now_s - f.t_s, 1)} s ago (filled)`];
    if (f.predicted_pose) parts.push(`green: predicted now, ${fmt(f.predicted_ahead_s, 1)} s ahead of the report`);
    if (f.prediction_error_m !== null && f.prediction_error_m !== undefined) parts.push(`${fmt(f.prediction_error_m, 2)} m from the true pose (dashed blue)`);
    note.textContent = parts.join('; ');
  }
  c.dataset.robotX = f.pose.x_m.toFixed(3);
  c.dataset.robotY = f.pose.y_m.toFixed(3);
  c.dataset.tick = String(f.tick);
}

// ---------- slow frames: state, sensors, presence, policy ----------

function onSlow(f) {
  lastSlow = f;
  const st = f.state;
  const b = $('banner');
  b.textContent = st.lateness.message;
  b.classList.toggle('late', st.lateness.late);
  const d = st.driver;
  if (target === null) {
    $('driver').textContent = driverText(d);
    if (me) me.driver = d.kind === 'human' && d.user === me.user;
  } else {
    // Another robot: its own gateway holds its lease; this one knows only
    // whether a user of this dashboard holds it.
    const row = f.fleet.find((r) => r.robot === target);
    const mine = !!(me && row && row.held_here_by === me.user);
    if (me) me.driver = mine;
    if (!mine && targetDriver && targetDriver.kind === 'human' && targetDriver.user.startsWith(`${me && me.user}@`)) targetDriver = null;
    $('driver').textContent = mine ? `${me.user} (through ${target}'s gateway)` : (targetDriver ? driverText(targetDriver) : 'not you (ask its gateway: take control)');
  }
  $('drive-robot').textContent = target === null ? `${st.robot} (this gateway's)` : target;
  updateControls();
  // The fleet.
  const ft = $('fleet').querySelector('tbody');
  ft.replaceChildren(...f.fleet.map((r) => {
    const tr = document.createElement('tr');
    if (r.estop) tr.className = 'stale';
    const state = r.estop ? 'E-STOP' : `${r.mode}, to ${r.goal}${r.safety === 'none' ? '' : ` (${r.safety.replace(/_/g, ' ')})`}`;
    for (const [txt, cls] of [
      [r.this_gateway ? `${r.robot} (driven here)` : r.robot], [state], [`${fmt(r.v_mps)} m/s`, 'num'],
      [r.downlink_delay_s === null ? '—' : `${fmt(r.downlink_delay_s, 1)} s`, 'num'], [r.controller],
      [r.policy_version === null ? '—' : `v${r.policy_version}`, 'num'],
    ]) {
      const td = document.createElement('td');
      td.textContent = txt;
      if (cls) td.className = cls;
      tr.appendChild(td);
    }
    const td = document.createElement('td');
    const pick = document.createElement('button');
    pick.type = 'button';
    pick.className = 'pick';
    pick.dataset.robot = r.robot;
    const picked = r.this_gateway ? target === null : target === r.robot;
    pick.textContent = picked ? 'Driving' : 'Drive';
    pick.disabled = picked;
    pick.addEventListener('click', () => pickRobot(r.this_gateway ? null : r.robot));
    td.appendChild(pick);
    const stop = document.createElement('button');
    stop.type = 'button';
    stop.className = 'estop-one';
    stop.dataset.robot = r.robot;
    stop.textContent = 'Stop';
    stop.disabled = !me || me.role === 'viewer';
    stop.addEventListener('click', () => send('/api/v1/estop', { engaged: true, robot: r.robot, reason: `dashboard: stop ${r.robot}` }, `E-STOP ${r.robot}`));
    td.appendChild(stop);
    tr.appendChild(td);
    return tr;
  }));
  // Sensors.
  const tb = $('sensors').querySelector('tbody');
  tb.replaceChildren(...f.sensors.map((r) => {
    const tr = document.createElement('tr');
    if (r.stale) tr.className = 'stale';
    for (const [txt, cls] of [[r.sensor], [r.kind], [sensorValue(r.value)], [r.age_s === null ? '—' : `${fmt(r.age_s, 1)} s${r.stale ? ' (stale)' : ''}`, 'num']]) {
      const td = document.createElement('td');
      td.textContent = txt;
      if (cls) td.className = cls;
      tr.appendChild(td);
    }
    return tr;
  }));
  // Vitals at B.
  const vit = f.sensors.find((r) => r.kind === 'vitals');
  if (vit && vit.withheld) {
    for (const id of ['hr', 'spo2', 'rr']) $(id).textContent = '—';
    $('vitals-age').textContent = `${vit.sensor}: clinicians only`;
  } else if (vit) {
    $('hr').textContent = fmt(vit.value.heart_rate_bpm, 0);
    $('spo2').textContent = fmt(vit.value.spo2_pct, 0);
    $('rr').textContent = fmt(vit.value.resp_rate_bpm, 0);
    $('vitals-age').textContent = `${vit.sensor}, ${fmt(vit.age_s, 1)} s old${vit.stale ? ' — STALE' : ''}`;
  }
  // Presence.
  $('presence').replaceChildren(...f.presence.map((p) => {
    const li = document.createElement('li');
    li.className = p.alive ? 'alive' : '';
    li.textContent = `${p.service}/${p.instance} — ${p.alive ? 'up' : 'DOWN'} (seen ${new Date(p.since_unix_s * 1000).toLocaleTimeString()})`;
    return li;
  }));
  // Policy.
  const v = f.policy ? f.policy.version : null;
  $('policy-version').textContent = v === null ? '(none published yet)' : `v${v}, ${f.policy.updates} updates, ${f.policy.episodes} episodes`;
  const last = f.rollout.last;
  const stepSeen = last ? `${last.step}@${last.t_s}` : null;
  if (v !== policySeen || stepSeen !== rolloutSeen) { policySeen = v; rolloutSeen = stepSeen; refreshPolicy(); }
}

// The staged rollout: what every robot drives, what is on trial at the canary, its latest steps.
function showRollout(r) {
  if (r.canary === null) {
    $('rollout').textContent = '';
    $('rollout-steps').replaceChildren();
    return;
  }
  const fleet = r.fleet_version === null ? 'none yet' : `v${r.fleet_version}`;
  const trial = r.candidate === null ? 'nothing on trial' : `v${r.candidate} on trial at ${r.canary}`;
  $('rollout').textContent = `Staged rollout: the fleet drives ${fleet}; ${trial} (canary ${r.canary}).`;
  $('rollout-steps').replaceChildren(...r.steps.slice(-6).reverse().map((s) => {
    const li = document.createElement('li');
    li.className = s.step === 'rolled_back' ? '' : 'alive';
    li.textContent = `t ${fmt(s.t_s, 0)} s: v${s.version} ${s.step.replace('_', ' ')}${s.detail ? ' — ' + s.detail : ''}`;
    return li;
  }));
}

function sensorValue(v) {
  if (v === null) return 'withheld (clinicians only)';
  switch (v.type) {
    case 'occupancy': return `${v.count} people in ${v.zone}`;
    case 'door': return v.open_frac < 0.05 ? 'closed' : `open ${fmt(100 * v.open_frac, 0)} %`;
    case 'range': return `${fmt(v.range_m)} of ${fmt(v.max_range_m, 0)} m`;
    case 'vitals': return `HR ${fmt(v.heart_rate_bpm, 0)}, SpO₂ ${fmt(v.spo2_pct, 0)} %, RR ${fmt(v.resp_rate_bpm, 0)}`;
    default: return JSON.stringify(v);
  }
}

async function refreshPolicy() {
  try {
    const p = await api('GET', '/api/v1/policy');
    const h = p.history;
    trainPlot.setData([h.map((x) => x.version), h.map((x) => x.avg_reward), h.map((x) => x.avg_q)]);
    $('train-note').textContent = h.length ? `${h.length} policy versions received` :
      'No policy yet: the learner publishes once it has trained (ward up --controller ddpg).';
    showRollout(p.rollout);
  } catch (e) { if (e.status === 401) showLogin('Your session ended; log in again.'); }
}

async function refreshAudit() {
  try {
    const rows = await api('GET', '/api/v1/audit?limit=12&humans=true');
    $('audit').querySelector('tbody').replaceChildren(...rows.map((r) => {
      const tr = document.createElement('tr');
      for (const txt of [r.user, r.action, r.outcome, r.delay_s === null ? (r.kind === 'command' || r.kind === 'estop' ? 'waiting…' : '') : `${fmt(r.delay_s, 2)} s`]) {
        const td = document.createElement('td'); td.textContent = txt; tr.appendChild(td);
      }
      return tr;
    }));
  } catch (e) { if (e.status === 401) showLogin('Your session ended; log in again.'); }
}

// ---------- driving ----------

function updateControls() {
  if (!me) return;
  const canOperate = me.role !== 'viewer';
  const driving = canOperate && me.driver;
  $('take').disabled = !canOperate || me.driver;
  $('release').disabled = !driving && me.role !== 'admin';
  for (const id of ['speed', 'send-speed', 'stop']) $(id).disabled = !driving;
  for (const b of document.querySelectorAll('[data-mode],[data-goal]')) b.disabled = !driving;
  $('estop').disabled = !canOperate;
  $('estop-all').disabled = !canOperate;
  for (const b of document.querySelectorAll('.estop-one')) b.disabled = !canOperate;
  $('estop-release').disabled = !(driving || me.role === 'admin');
}

function robotQuery() { return target === null ? '' : `?robot=${encodeURIComponent(target)}`; }
function driverText(d) { return d.kind === 'human' ? d.user : (d.kind === 'script' ? 'scripted operator' : 'nobody'); }
function pickRobot(robot) {
  target = robot;
  targetDriver = null;
  if (me) me.driver = false;
  $('drive-robot').textContent = robot === null ? 'this gateway\'s' : robot;
  result(robot === null ? 'Driving this gateway\'s robot.' : `Driving ${robot} through its own gateway: take control first.`);
  if (lastSlow) onSlow(lastSlow); else updateControls();
}

function result(msg, bad) {
  const r = $('cmd-result');
  r.textContent = msg;
  r.style.color = bad ? 'var(--bad)' : '';
  if (bad) toast(msg);
}

async function send(path, body, what) {
  try {
    const r = await api('POST', path, body);
    result(`${what}: sent (seq ${r.seq}); the robot acknowledges it when it arrives.`);
    return r;
  } catch (e) {
    result(`${what}: ${e.message} (${e.status})`, true);
    if (e.status === 401) showLogin('Your session ended; log in again.');
    return null;
  }
}

$('take').addEventListener('click', async () => {
  try {
    const r = await api('POST', `/api/v1/control/take${robotQuery()}`);
    const you = target === null ? me.user : `${me.user}@`;
    me.driver = r.driver.kind === 'human' && (target === null ? r.driver.user === you : r.driver.user.startsWith(you));
    if (target !== null) targetDriver = r.driver;
    $('driver').textContent = me.driver ? driverText(r.driver) : $('driver').textContent;
    result('You have control. The scripted operator yields.');
  } catch (e) { result(`take control: ${e.message}`, true); }
  updateControls();
});

$('release').addEventListener('click', async () => {
  try {
    const r = await api('POST', `/api/v1/control/release${robotQuery()}`);
    if (target !== null) targetDriver = r.driver;
    me.driver = false;
    result('Control released.');
  } catch (e) { result(`release: ${e.message}`, true); }
  updateControls();
});

const speedInput = $('speed');
speedInput.addEventListener('input', () => { $('speed-val').textContent = fmt(speedInput.value); });
speedInput.addEventListener('change', () => sendSpeed());
$('send-speed').addEventListener('click', () => sendSpeed());
function sendSpeed() {
  const v = Number(speedInput.value);
  return send(`/api/v1/cmd/speed${robotQuery()}`, { v_mps: v }, `speed ${fmt(v)} m/s`);
}
$('stop').addEventListener('click', () => {
  speedInput.value = 0; $('speed-val').textContent = fmt(0);
  send(`/api/v1/cmd/stop${robotQuery()}`, undefined, 'stop');
});
$('estop').addEventListener('click', () => send('/api/v1/estop', target === null ? { engaged: true, reason: 'dashboard E-stop button' } : { engaged: true, robot: target, reason: 'dashboard E-stop button' }, 'E-STOP'));
$('estop-all').addEventListener('click', () => send('/api/v1/estop', { engaged: true, robot: 'all', reason: 'dashboard: stop all robots' }, 'E-STOP all robots'));
$('estop-release').addEventListener('click', () => send('/api/v1/estop', target === null ? { engaged: false, reason: 'released from the dashboard' } : { engaged: false, robot: target, reason: 'released from the dashboard' }, 'E-stop release'));
for (const b of document.querySelectorAll('[data-mode]')) {
  b.addEventListener('click', () => send(`/api/v1/cmd/mode${robotQuery()}`, { mode: b.dataset.mode }, `mode ${b.dataset.mode}`));
}
for (const b of document.querySelectorAll('[data-goal]')) {
  b.addEventListener('click', () => send(`/api/v1/cmd/goal${robotQuery()}`, { goal: b.dataset.goal }, `goal ${b.dataset.goal.toUpperCase()}`));
}

let keyTimer = null;
document.addEventListener('keydown', (ev) => {
  if (!me || $('dash-view').classList.contains('hidden')) return;
  if (ev.target instanceof HTMLInputElement && ev.target.type !== 'range') return;
  if (ev.key === 'Escape' && !$('estop').disabled) { ev.preventDefault(); $('estop').click(); return; }
  if (speedInput.disabled) return;
  if (ev.key === 'ArrowUp' || ev.key === 'ArrowDown') {
    ev.preventDefault();
    const v = Math.min(1.5, Math.max(0, Number(speedInput.value) + (ev.key === 'ArrowUp' ? KEY_STEP_MPS : -KEY_STEP_MPS)));
    speedInput.value = v.toFixed(2);
    $('speed-val').textContent = fmt(v);
    clearTimeout(keyTimer);
    keyTimer = setTimeout(sendSpeed, 200);
  } else if (ev.key === ' ') {
    ev.preventDefault();
    $('stop').click();
  }
});

(async () => {
  try {
    me = await api('GET', '/api/v1/me');
  } catch (_) {
    showLogin();
    return;
  }
  if (me.must_change_password) {
    $('login-view').classList.remove('hidden');
    showPasswordForm();
  } else {
    await showDash();
  }
})();
