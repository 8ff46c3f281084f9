// Kamanbaré base station page: one WebSocket to the robot's web_station node.
// Protocol (kamanbare_mission PROTOCOL.md, "Browser base station"): the first message is the
// auth request with the token typed in; then commands as {"id", "command", "args"}; the station
// pushes {"stream": "telemetry" | "inspection" | "inspections" | "live" | "diagnostics", "data"}.
'use strict';

const WINDOW_S = 10;                       // seconds of sim time in the plots
const COLORS = ['#1565c0', '#c62828', '#2e7d32', '#ef6c00'];
const $ = (id) => document.getElementById(id);

let ws = null;
let nextId = 1;
const pending = new Map();                 // request id -> command name
const cpg = [];                            // [t, H1, H2, H3, H4]
const gait = [];                           // [t, stance bits] at each change
let tNow = null;
let lastLive = null;
let lastStatus = null;
const inspections = [];
const diagnostics = [];
const counts = { frames: 0, cpgSamples: 0, clawUpdates: 0, statuses: 0, states: [] };
window.kamanbare = counts;                 // read by the browser test
let frameTimes = [];

function fmt(v, digits) {
  return (v === null || v === undefined || Number.isNaN(v)) ? '-' : Number(v).toFixed(digits);
}

function setLink(on, text) {
  const el = $('link');
  el.textContent = text;
  el.className = 'link ' + (on ? 'on' : 'off');
}

function send(command, args) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return null;
  const id = nextId++;
  pending.set(id, command);
  ws.send(JSON.stringify({ id, command, args: args || {} }));
  return id;
}

function connect(token) {
  $('login-error').textContent = '';
  if (ws) { ws.onclose = null; ws.close(); }
  const scheme = location.protocol === 'https:' ? 'wss://' : 'ws://';
  ws = new WebSocket(scheme + location.host + '/ws');
  let authed = false;
  ws.onopen = () => {
    setLink(false, 'authenticating');
    ws.send(JSON.stringify({ id: 'auth', command: 'auth', args: { token } }));
  };
  ws.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch (e) { return; }
    if (msg.stream) { onStream(msg.stream, msg.data); return; }
    if (msg.id === 'auth') {
      if (msg.result && msg.result.authenticated) {
        authed = true;
        $('login').hidden = true;
        $('dash').hidden = false;
        setLink(true, 'connected');
      } else if (msg.error) {
        $('login-error').textContent = 'refused: ' + msg.error.code + ': ' + msg.error.message;
      }
      return;
    }
    if (msg.id === null && msg.error) {
      const where = authed ? $('reply') : $('login-error');
      where.textContent = msg.error.code + ': ' + msg.error.message;
      where.className = 'refused';
      return;
    }
    onReply(msg);
  };
  ws.onclose = (ev) => {
    setLink(false, 'disconnected' + (ev.reason ? ': ' + ev.reason : ''));
    if (!authed) {
      if (!$('login-error').textContent) $('login-error').textContent = 'connection closed (' + ev.code + ')';
    } else {
      $('login').hidden = false;
      $('dash').hidden = true;
    }
    ws = null;
  };
}

function onReply(msg) {
  const command = pending.get(msg.id) || '?';
  pending.delete(msg.id);
  const el = $('reply');
  if (msg.error) {
    el.textContent = command + ' refused (' + msg.error.code + '): ' + msg.error.message;
    el.className = 'refused';
  } else {
    const r = msg.result || {};
    const text = r.message !== undefined ? r.message : JSON.stringify(r);
    el.textContent = command + (r.accepted === false ? ' not accepted: ' : ' accepted: ') + text;
    el.className = r.accepted === false ? 'refused' : 'accepted';
  }
}

function onStream(stream, data) {
  if (stream === 'live') onLive(data);
  else if (stream === 'telemetry') onStatus(data);
  else if (stream === 'inspection') addInspections([data]);
  else if (stream === 'inspections') addInspections(data || []);
  else if (stream === 'diagnostics') addDiagnostics(data || []);
}

function onStatus(s) {
  lastStatus = s;
  counts.statuses++;
  if (counts.states[counts.states.length - 1] !== s.state) counts.states.push(s.state);
  $('state').textContent = s.state || '?';
  $('reason').textContent = s.reason || '';
  $('target').textContent = fmt(s.target_height_m, 2);
  $('height').textContent = s.height_valid === false ? 'invalid (' + (s.height_invalid_reason || '') + ')'
    : fmt(s.height_m, 3);
  const b = s.battery || {};
  $('battery').textContent = (b.voltage === null || b.voltage === undefined ? '-' : fmt(b.voltage, 2) + ' V')
    + (b.fraction === null || b.fraction === undefined ? '' : ' (' + fmt(100 * b.fraction, 0) + ' %)')
    + (b.status ? ' ' + b.status : '');
  $('gait-name').textContent = s.gait || '-';
  $('speed').textContent = fmt(s.speed_mps, 3);
  const h = s.history || [];
  if (h.length) {
    const last = h[h.length - 1];
    $('step').textContent = fmt(last.t, 1) + ' s: ' + last.from + ' → ' + last.to + (last.reason ? ' (' + last.reason + ')' : '');
  }
  renderClaws();
}

function onLive(d) {
  counts.frames++;
  const now = performance.now();
  frameTimes.push(now);
  frameTimes = frameTimes.filter((t) => now - t < 5000);
  $('rate').textContent = 'live frames: ' + (frameTimes.length / 5).toFixed(1) + ' per second';
  for (const row of d.cpg || []) { cpg.push(row); counts.cpgSamples++; }
  for (const row of d.gait || []) gait.push(row);
  if (d.t !== null && d.t !== undefined) tNow = d.t;
  if (tNow !== null) {
    while (cpg.length && cpg[0][0] < tNow - WINDOW_S) cpg.shift();
    while (gait.length > 1 && gait[1][0] < tNow - WINDOW_S) gait.shift();
  }
  if (cpg.length > 20000) cpg.splice(0, cpg.length - 20000);
  if (gait.length > 20000) gait.splice(0, gait.length - 20000);
  lastLive = d;
  $('simtime').textContent = fmt(tNow, 2);
  if (d.truth) $('truth').textContent = fmt(d.truth.height_m, 3);
  renderClaws();
  drawCpg();
  drawGait();
}

function clawLetter(k) {
  const name = 'claw' + k;
  const c = lastLive && lastLive.claws ? lastLive.claws[name] : null;
  if (c && c.truth === 1) return 'G';
  if (c && c.truth === 2) return 'S';
  if (c && c.stance !== null && c.stance !== undefined) return c.stance ? 'C' : 'O';
  const leg = lastStatus && lastStatus.legs ? lastStatus.legs['LEG' + k] : null;
  if (leg && leg.gripping !== undefined && leg.gripping !== null) return leg.gripping ? 'C' : 'O';
  return '?';
}

function renderClaws() {
  counts.clawUpdates++;
  for (let k = 1; k <= 4; k++) {
    const el = $('claw' + k);
    const letter = clawLetter(k);
    const c = lastLive && lastLive.claws ? lastLive.claws['claw' + k] : null;
    el.className = 'claw ' + letter;
    el.querySelector('b').textContent = letter;
    el.querySelector('small').textContent = c && c.angle !== null ? fmt(c.angle, 2) + ' rad' : '';
  }
}

function axes(ctx, w, h, t0) {
  ctx.clearRect(0, 0, w, h);
  ctx.strokeStyle = '#ddd';
  ctx.fillStyle = '#888';
  ctx.font = '11px sans-serif';
  for (let s = Math.ceil(t0); s <= t0 + WINDOW_S; s++) {
    const x = (s - t0) / WINDOW_S * w;
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, h); ctx.stroke();
    ctx.fillText(s.toFixed(0) + ' s', x + 2, h - 3);
  }
}

function drawCpg() {
  const canvas = $('cpg');
  const ctx = canvas.getContext('2d');
  const w = canvas.width, h = canvas.height;
  const t0 = (tNow === null ? 0 : tNow) - WINDOW_S;
  axes(ctx, w, h, t0);
  let lim = 0.1;
  for (const r of cpg) for (let k = 1; k <= 4; k++) if (r[k] !== null) lim = Math.max(lim, Math.abs(r[k]));
  ctx.strokeStyle = '#bbb';
  ctx.beginPath(); ctx.moveTo(0, h / 2); ctx.lineTo(w, h / 2); ctx.stroke();
  for (let k = 1; k <= 4; k++) {
    ctx.strokeStyle = COLORS[k - 1];
    ctx.beginPath();
    let started = false;
    for (const r of cpg) {
      if (r[k] === null) { started = false; continue; }
      const x = (r[0] - t0) / WINDOW_S * w;
      const y = h / 2 - r[k] / lim * (h / 2 - 8);
      if (started) ctx.lineTo(x, y); else { ctx.moveTo(x, y); started = true; }
    }
    ctx.stroke();
    ctx.fillStyle = COLORS[k - 1];
    ctx.fillText('H' + k, 6 + 28 * (k - 1), 12);
  }
  ctx.fillStyle = '#888';
  ctx.fillText('±' + lim.toFixed(2), w - 50, 12);
  canvas.dataset.samples = String(cpg.length);
}

function drawGait() {
  const canvas = $('gaitplot');
  const ctx = canvas.getContext('2d');
  const w = canvas.width, h = canvas.height;
  const t0 = (tNow === null ? 0 : tNow) - WINDOW_S;
  axes(ctx, w, h, t0);
  const rowH = (h - 16) / 4;
  ctx.font = '11px sans-serif';
  for (let k = 0; k < 4; k++) {
    ctx.fillStyle = '#222';
    for (let i = 0; i < gait.length; i++) {
      const [t, bits] = gait[i];
      if (!(bits & (1 << k))) continue;
      const tEnd = i + 1 < gait.length ? gait[i + 1][0] : tNow;
      const x0 = Math.max(0, (t - t0) / WINDOW_S * w);
      const x1 = (tEnd - t0) / WINDOW_S * w;
      if (x1 > x0) ctx.fillRect(x0, k * rowH + 3, x1 - x0, rowH - 6);
    }
  }
  for (let k = 0; k < 4; k++) {            // labels on top of the bars
    ctx.fillStyle = 'rgba(255, 255, 255, 0.85)';
    ctx.fillRect(0, k * rowH + rowH / 2 - 8, 40, 16);
    ctx.fillStyle = '#444';
    ctx.fillText('LEG' + (k + 1), 4, k * rowH + rowH / 2 + 4);
  }
  canvas.dataset.changes = String(gait.length);
}

function addInspections(samples) {
  for (const s of samples) {
    if (!s || inspections.some((x) => x.seq === s.seq)) continue;
    inspections.push(s);
  }
  inspections.sort((a, b) => b.seq - a.seq);
  inspections.length = Math.min(inspections.length, 20);
  const body = $('inspections').querySelector('tbody');
  body.textContent = '';
  for (const s of inspections) {
    const tr = document.createElement('tr');
    const faults = s.faults ? Object.keys(s.faults).join(', ') : '';
    for (const v of [s.seq, fmt(s.height_m, 3), fmt(s.temperature_c, 1), fmt(s.relative_humidity, 2),
      fmt(s.illuminance_lux, 0), s.trigger || '', faults]) {
      const td = document.createElement('td');
      td.textContent = v;
      tr.appendChild(td);
    }
    body.appendChild(tr);
  }
}

function addDiagnostics(entries) {
  for (const e of entries) diagnostics.unshift(e);
  diagnostics.length = Math.min(diagnostics.length, 50);
  const ul = $('diagnostics');
  ul.textContent = '';
  for (const e of diagnostics) {
    const li = document.createElement('li');
    li.className = e.level;
    li.textContent = fmt(e.t, 1) + ' s ' + e.level + ' ' + e.name + ': ' + e.message;
    ul.appendChild(li);
  }
}

function num(id) {
  const v = $(id).value.trim();
  return v === '' ? null : Number(v);
}

document.addEventListener('DOMContentLoaded', () => {
  $('login-form').addEventListener('submit', (ev) => {
    ev.preventDefault();
    const token = $('token').value;
    $('token').value = '';
    connect(token);
  });
  $('cmd-climb').onclick = () => send('climb_to', { height: num('climb-height') });
  $('cmd-descend').onclick = () => send('descend', { height: num('descend-height') || 0 });
  $('cmd-inspect').onclick = () => send('inspect');
  $('cmd-hold').onclick = () => send('hold');
  $('cmd-stop').onclick = () => send('stop');
  $('cmd-reset').onclick = () => {
    const h = num('reset-height');
    send('reset', h === null ? {} : { height: h });
  };
  $('cmd-gait').onclick = () => {
    const speed = num('gait-speed');
    send('set_gait', speed === null ? { gait: $('gait').value } : { gait: $('gait').value, speed });
  };
});
