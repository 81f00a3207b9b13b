// teleop operator console: reads the daemon's live stream (GET /events),
// draws its state, and sends the operator's commands (POST /switch-on, /read,
// /switch-off, /stop) with the operator token. Plain JavaScript and Canvas;
// nothing is loaded from anywhere but this endpoint.
'use strict';
(() => {
  const KEY = 'teleop-operator-token'; // sessionStorage: gone with the tab
  const WINDOW_S = 5; // plot window (s)
  const JOINTS = ['base', 'link 2', 'end effector'];
  const css = getComputedStyle(document.documentElement);
  const colour = name => css.getPropertyValue(name).trim();
  const C = {
    leader: colour('--leader'), follower: colour('--follower'),
    j: [colour('--j0'), colour('--j1'), colour('--j2')],
    grid: '#232a33', axis: '#8b95a3',
  };
  const $ = id => document.getElementById(id);

  let token = sessionStorage.getItem(KEY) || '';
  let control = false; // the endpoint said this console may operate
  let openEndpoint = false; // the endpoint checks no token at all
  let side = null;
  let last = null; // latest sample
  const buf = []; // samples inside the plot window
  let dirty = true;
  let stream = null; // AbortController of the running stream

  const auth = () => (token ? { Authorization: 'Bearer ' + token } : {});
  const fmt = (v, d = 1) => (v === null || v === undefined ? '—' : v.toFixed(d));
  const deg = a => (a ? a.map(v => fmt(v, 1) + '°').join('  ') : 'unknown');

  // ---- access -------------------------------------------------------------

  async function checkAccess() {
    let ok = false;
    let note = '';
    try {
      const r = await fetch('/access', { headers: auth(), cache: 'no-store' });
      const body = await r.json().catch(() => ({}));
      if (r.ok && body.control) {
        ok = true;
        openEndpoint = !body.protected;
        note = openEndpoint
          ? 'This endpoint checks no token: anyone on this host can operate it.'
          : 'Token accepted.';
      } else if (token) {
        note = 'Token refused: ' + (body.error || r.status) + '.';
      }
    } catch (e) {
      note = 'Endpoint unreachable.';
    }
    setControl(ok, note);
  }

  function setControl(ok, note) {
    control = ok;
    $('controls').hidden = !ok;
    for (const b of document.querySelectorAll('#controls button')) b.disabled = true;
    $('readonly').hidden = ok;
    $('auth').textContent = ok ? 'control' : 'read-only';
    $('auth').className = 'pill ' + (ok ? 'on' : token ? 'bad' : 'off');
    $('token-note').textContent = note;
    $('token-forget').hidden = !token;
    $('token-form').hidden = ok && openEndpoint;
    if (last) applyState(last);
  }

  $('token-form').addEventListener('submit', e => {
    e.preventDefault();
    token = $('token').value.trim();
    $('token').value = '';
    if (token) sessionStorage.setItem(KEY, token);
    else sessionStorage.removeItem(KEY);
    checkAccess();
    startStream();
  });
  $('token-forget').addEventListener('click', () => {
    token = '';
    sessionStorage.removeItem(KEY);
    checkAccess();
    startStream();
  });

  // ---- commands -----------------------------------------------------------

  async function command(path, label) {
    if (!control) return;
    const out = $('last');
    out.textContent = label + ' …';
    try {
      const r = await fetch('/' + path, { method: 'POST', headers: auth() });
      const body = await r.json().catch(() => ({}));
      out.textContent = label + ' → ' + (body.ok ? 'ok' : 'refused: ' + (body.error || 'HTTP ' + r.status));
      if (r.status === 401) setControl(false, 'Token refused: ' + (body.error || '') + '.');
    } catch (e) {
      out.textContent = label + ' → no answer from the endpoint';
    }
  }

  const other = () => (side === 'leader' ? 'follower' : 'leader');

  function poseLines() {
    const s = last;
    if (!s) return '';
    let worst = '';
    if (s.error_deg) {
      let j = 0;
      for (let i = 1; i < 3; i++) if (Math.abs(s.error_deg[i]) > Math.abs(s.error_deg[j])) j = i;
      worst = `<p>Largest leader–follower difference now: <b>${fmt(Math.abs(s.error_deg[j]))}°</b> (${JOINTS[j]}). When teleoperation starts the follower moves by that much to take up the leader's pose.</p>`;
    }
    return `<ul><li>leader joints: ${deg(s.leader_deg)}</li><li>follower joints: ${deg(s.follower_deg)}</li></ul>` + worst;
  }

  const confirmations = {
    'switch-on': () => ({
      title: `SWITCH ON the ${side} amplifiers?`,
      ok: `Switch on the ${side}`,
      body:
        (side === 'follower'
          ? '<p>This powers the hydraulic amplifiers of the <b>follower arm</b>: the base motor and the servo valves of link 2 and the end effector. The arm holds still until Read has been pressed on both sides; from then on it follows the leader\'s joints.</p>'
          : '<p>This powers the amplifiers of the <b>leader device\'s</b> motors. They stay passive until Read has been pressed on both sides; from then on the handle pushes back with the follower\'s reaction-torque estimate τ̂<sub>e</sub>.</p>') +
        poseLines(),
    }),
    read: () =>
      side === 'leader'
        ? {
          title: 'Read on the leader?',
          ok: 'Read on the leader',
          body:
            '<p>The leader starts sending its encoder positions. Next press Read on the <b>follower\'s</b> console: teleoperation starts then, and the follower arm begins to move.</p>' +
            poseLines(),
        }
        : {
          title: 'Read on the follower: start teleoperation?',
          ok: 'Start teleoperation',
          body:
            '<p>Teleoperation starts at once: the <b>follower arm</b> follows the leader\'s joints and the leader\'s handle reflects τ̂<sub>e</sub>. The follower refuses if the two are further apart than its allowed misalignment.</p>' +
            poseLines(),
        },
    stop: () => ({
      title: `Shut down the ${side} daemon?`,
      ok: `Shut down the ${side}`,
      body: `<p>Amplifiers off, a shutdown notice to the ${other()}, then the ${side} process exits. ${
        side === 'leader' ? 'The follower keeps reconnecting until a leader runs again.' : 'The leader waits for a follower.'
      } This console cannot start it again.</p>`,
    }),
  };

  let pending = null;
  function ask(path, label) {
    const c = confirmations[path]();
    $('confirm-title').textContent = c.title;
    $('confirm-body').innerHTML = c.body;
    $('confirm-ok').textContent = c.ok;
    pending = () => command(path, label);
    $('confirm').showModal();
    $('confirm-cancel').focus();
  }
  $('confirm-ok').addEventListener('click', () => {
    $('confirm').close();
    const p = pending;
    pending = null;
    if (p) p();
  });
  $('confirm-cancel').addEventListener('click', () => {
    pending = null;
    $('confirm').close();
  });

  $('btn-on').addEventListener('click', () => ask('switch-on', 'SWITCH ON'));
  $('btn-read').addEventListener('click', () => ask('read', 'Read'));
  $('btn-shutdown').addEventListener('click', () => ask('stop', 'Shut down'));
  $('btn-off').addEventListener('click', () => command('switch-off', 'SWITCH OFF'));

  // Space is the stop button: switch off, no confirmation, whatever has the
  // focus (but the token field), even over an open dialog, whose buttons it
  // then does not press.
  const isSpace = e => e.code === 'Space' || e.key === ' ';
  window.addEventListener('keydown', e => {
    if (!isSpace(e) || e.target === $('token')) return;
    e.preventDefault();
    e.stopPropagation();
    if (e.repeat) return;
    pending = null;
    if ($('confirm').open) $('confirm').close();
    command('switch-off', 'STOP (space)');
  }, true);
  window.addEventListener('keyup', e => {
    if (isSpace(e) && e.target !== $('token')) {
      e.preventDefault();
      e.stopPropagation();
    }
  }, true);

  // ---- state --------------------------------------------------------------

  function lamp(id, text, cls) {
    const el = $(id);
    el.textContent = text;
    el.className = 'lamp' + (cls ? ' ' + cls : '');
  }

  function step(id, done, next) {
    $(id).className = done ? 'done' : next ? 'next' : '';
  }

  function applyState(s) {
    if (side !== s.side) {
      side = s.side;
      $('side').textContent = side;
      $('side').className = 'badge ' + side;
      $('st-partner-name').textContent = other()[0].toUpperCase() + other().slice(1);
      document.title = `teleop ${side} console`;
    }
    lamp('st-link', s.link ? 'GREEN' : 'RED', s.link ? 'green' : 'red');
    lamp('st-amps', s.holding ? 'HOLDING' : s.amplifiers ? 'ON' : 'OFF', s.holding || s.amplifiers ? 'amber' : '');
    lamp('st-read', s.read ? 'pressed' : '—', s.read ? 'blue' : '');
    const p = s.partner;
    lamp('st-partner', p ? (p.amplifiers ? 'amps ON' : 'amps off') + (p.read ? ' · Read' : '') : 'no state', p && p.amplifiers ? 'amber' : '');
    lamp('st-teleop', s.teleoperating ? 'RUNNING' : s.aligning ? 'ALIGNING' : s.finished ? 'daemon stopped' : 'stopped', s.teleoperating ? 'green' : s.aligning ? 'amber' : '');

    const f = s.fault;
    const cause = $('fault-cause');
    if (f) {
      cause.textContent = f.cause;
      cause.className = 'fault';
      $('fault-detail').textContent = `latched at ${fmt(f.at_s, 3)} s (daemon clock)` +
        (s.station_fault ? ` · station: ${s.station_fault}` : '') +
        ' · SWITCH ON over a green link clears it';
    } else {
      cause.textContent = 'none';
      cause.className = 'fault-none';
      $('fault-detail').textContent = s.station_fault ? `last station fault: ${s.station_fault}` : '';
    }
    $('fault-card').classList.toggle('active', !!f);

    const mine = { amps: s.amplifiers, read: s.read };
    const theirs = { amps: !!(p && p.amplifiers), read: !!(p && p.read) };
    const leader = side === 'leader' ? mine : theirs;
    const follower = side === 'leader' ? theirs : mine;
    const on = mine.amps && theirs.amps;
    step('step-link', s.link, !s.link);
    step('step-on', s.link && on, s.link && !on);
    step('step-lread', s.link && leader.read, s.link && on && !leader.read);
    step('step-fread', s.teleoperating, s.link && on && leader.read && !follower.read);

    if (control) {
      const live = !s.finished;
      $('btn-on').disabled = !(live && s.link && !s.amplifiers);
      const waiting = side === 'follower' && !(p && p.read);
      $('btn-read').disabled = !(live && s.link && s.amplifiers && !s.read && !waiting);
      $('btn-read').title = waiting && s.amplifiers ? 'press Read on the leader first' : '';
      $('btn-off').disabled = !live;
      $('btn-shutdown').disabled = !live;
    }
  }

  function applyReport(r) {
    const l = r.control_loop;
    const k = r.link_stats;
    const parts = [
      `loop lateness p50 ${fmt(l.lateness.p50_us, 0)} / p99 ${fmt(l.lateness.p99_us, 0)} µs`,
      `deadline misses ${l.misses}, skipped ticks ${l.skipped}`,
      k.rtt && k.rtt.count > 0
        ? `link RTT p50 ${fmt(k.rtt.p50_us, 0)} / p99 ${fmt(k.rtt.p99_us, 0)} µs`
        : 'link RTT: no measurement yet',
      `frames sent ${k.sent}, received ${k.received}, rejected ${k.rejected}`,
    ];
    if (r.link_auth) parts.push(`link security: ${r.link_auth.mode}`);
    const box = $('stats');
    box.replaceChildren(...parts.map(t => {
      const d = document.createElement('div');
      d.textContent = t;
      return d;
    }));
  }

  // ---- stream -------------------------------------------------------------

  function setStream(text, cls) {
    $('stream').textContent = 'stream: ' + text;
    $('stream').className = 'pill ' + cls;
  }

  function onEvent(kind, data) {
    if (kind === 'sample') {
      if (last && data.t_s < last.t_s) buf.length = 0; // the daemon restarted
      last = data;
      buf.push(data);
      while (buf.length && buf[0].t_s < data.t_s - WINDOW_S - 0.5) buf.shift();
      applyState(data);
      dirty = true;
    } else if (kind === 'status') {
      applyReport(data);
    }
  }

  async function readStream(signal) {
    const r = await fetch('/events', { headers: auth(), cache: 'no-store', signal });
    if (r.status === 401) {
      setStream('needs the operator token', 'bad');
      return 3000;
    }
    if (!r.ok || !r.body) {
      setStream('HTTP ' + r.status, 'bad');
      return 2000;
    }
    setStream('live, 50 Hz', 'on');
    const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
    let text = '';
    for (;;) {
      const { value, done } = await reader.read();
      if (done) break;
      text += value;
      let end;
      while ((end = text.indexOf('\n\n')) >= 0) {
        const block = text.slice(0, end);
        text = text.slice(end + 2);
        let kind = 'message';
        const data = [];
        for (const line of block.split('\n')) {
          if (line.startsWith('event:')) kind = line.slice(6).trim();
          else if (line.startsWith('data:')) data.push(line.slice(5).replace(/^ /, ''));
        }
        if (data.length) onEvent(kind, JSON.parse(data.join('\n')));
      }
    }
    setStream(last && last.finished ? 'daemon stopped' : 'ended, reconnecting', 'off');
    return 1000;
  }

  async function startStream() {
    if (stream) stream.abort();
    const me = new AbortController();
    stream = me;
    while (!me.signal.aborted) {
      let wait = 1000;
      try {
        wait = await readStream(me.signal);
      } catch (e) {
        if (me.signal.aborted) return;
        setStream('lost, reconnecting', 'bad');
      }
      await new Promise(done => setTimeout(done, wait));
      if (!control && token) checkAccess();
    }
  }

  // ---- drawing ------------------------------------------------------------

  function canvas(id) {
    const c = $(id);
    const r = c.getBoundingClientRect();
    const d = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(r.width * d));
    const h = Math.max(1, Math.round(r.height * d));
    if (c.width !== w || c.height !== h) {
      c.width = w;
      c.height = h;
    }
    const g = c.getContext('2d');
    g.setTransform(d, 0, 0, d, 0, 0);
    g.clearRect(0, 0, r.width, r.height);
    g.font = '11px system-ui, sans-serif';
    return [g, r.width, r.height];
  }

  function niceStep(raw) {
    const p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const m of [1, 2, 2.5, 5, 10]) if (m * p >= raw) return m * p;
    return 10 * p;
  }

  // One canvas, one or more rows stacked, each with its own y scale; a row is
  // {label, series: [{colour, dash, get}]}, get(sample) -> number or undefined.
  function plot(id, rows, unit, minSpan) {
    const [g, w, h] = canvas(id);
    const L = 46, R = 8, T = 4, B = 18, gap = 6;
    const rh = (h - T - B - gap * (rows.length - 1)) / rows.length;
    const now = last ? last.t_s : 0;
    const X = t => L + ((t - (now - WINDOW_S)) / WINDOW_S) * (w - L - R);
    rows.forEach((row, i) => {
      const top = T + i * (rh + gap);
      let lo = Infinity;
      let hi = -Infinity;
      for (const s of row.series) {
        for (const d of buf) {
          const v = s.get(d);
          if (v !== undefined && v !== null) {
            lo = Math.min(lo, v);
            hi = Math.max(hi, v);
          }
        }
      }
      if (!isFinite(lo)) {
        lo = -minSpan / 2;
        hi = minSpan / 2;
      }
      const span = Math.max(hi - lo, minSpan) * 1.2;
      const mid = (hi + lo) / 2;
      lo = mid - span / 2;
      hi = mid + span / 2;
      const strip = 16; // the row's label sits above its data, never on it
      const Y = v => top + strip + ((hi - v) / (hi - lo)) * (rh - strip - 2);
      g.strokeStyle = C.grid;
      g.lineWidth = 1;
      g.strokeRect(L + 0.5, top + 0.5, w - L - R - 1, rh - 1);
      const st = niceStep(span / 3);
      const digits = Math.max(0, -Math.floor(Math.log10(st) + 1e-9));
      g.fillStyle = C.axis;
      g.textAlign = 'right';
      g.textBaseline = 'middle';
      for (let v = Math.ceil(lo / st) * st; v <= hi; v += st) {
        const y = Math.round(Y(v)) + 0.5;
        g.beginPath();
        g.moveTo(L, y);
        g.lineTo(w - R, y);
        g.stroke();
        g.fillText(v.toFixed(digits), L - 6, y);
      }
      g.save();
      g.beginPath();
      g.rect(L, top, w - L - R, rh);
      g.clip();
      for (const s of row.series) {
        g.strokeStyle = s.colour;
        g.lineWidth = s.width || 1.5;
        g.setLineDash(s.dash || []);
        g.beginPath();
        let pen = false;
        for (const d of buf) {
          const v = s.get(d);
          if (v === undefined || v === null) {
            pen = false;
            continue;
          }
          if (pen) g.lineTo(X(d.t_s), Y(v));
          else g.moveTo(X(d.t_s), Y(v));
          pen = true;
        }
        g.stroke();
      }
      g.restore();
      g.setLineDash([]);
      const label = row.label ? `${row.label} (${unit})` : unit;
      g.textAlign = 'left';
      g.textBaseline = 'top';
      g.fillStyle = C.axis;
      g.fillText(label, L + 6, top + 3);
    });
    g.fillStyle = C.axis;
    g.textAlign = 'center';
    g.textBaseline = 'bottom';
    for (let k = 0; k <= WINDOW_S; k++) {
      const x = L + (k / WINDOW_S) * (w - L - R);
      g.textAlign = k === 0 ? 'left' : k === WINDOW_S ? 'right' : 'center';
      g.fillText(k === WINDOW_S ? 'now' : `${k - WINDOW_S} s`, x, h);
    }
  }

  const at = (key, j) => d => (d[key] ? d[key][j] : undefined);

  function sticks() {
    const views = [['stick-side', 0, 2], ['stick-top', 0, 1]];
    const s = last;
    const arms = s ? [[s.follower_arm, C.follower, [], 5], [s.leader_arm, C.leader, [6, 4], 2]] : [];
    const known = arms.filter(a => a[0]);
    let reach = 1.6;
    if (known.length) {
      const p = known[0][0];
      const len = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
      reach = len(p[0], p[1]) + len(p[1], p[2]);
    }
    for (const [id, a, b] of views) {
      const [g, w, h] = canvas(id);
      const scale = (Math.min(w, h) / 2 - 14) / reach;
      const cx = w / 2;
      const cy = h / 2;
      const P = q => [cx + q[a] * scale, cy - q[b] * scale];
      g.strokeStyle = C.grid;
      g.lineWidth = 1;
      g.beginPath();
      g.arc(cx, cy, reach * scale, 0, 2 * Math.PI);
      g.stroke();
      g.beginPath();
      g.moveTo(cx - reach * scale, cy);
      g.lineTo(cx + reach * scale, cy);
      g.moveTo(cx, cy - reach * scale);
      g.lineTo(cx, cy + reach * scale);
      g.stroke();
      g.fillStyle = C.axis;
      g.textAlign = 'left';
      g.textBaseline = 'top';
      g.fillText(`reach ${reach.toFixed(2)} m`, 6, 4);
      g.fillText(b === 2 ? 'z ↑  x →' : 'y ↑  x →', 6, 18);
      // the base: a pedestal below the pitch axis in the side view, the turntable from above
      g.fillStyle = '#30363d';
      if (b === 2) g.fillRect(cx - 10, cy, 20, 14);
      else {
        g.beginPath();
        g.arc(cx, cy, 10, 0, 2 * Math.PI);
        g.fill();
      }
      for (const [pts, col, dash, width] of known) {
        g.strokeStyle = col;
        g.fillStyle = col;
        g.lineWidth = width;
        g.lineCap = 'round';
        g.setLineDash(dash);
        g.beginPath();
        pts.forEach((q, i) => (i ? g.lineTo(...P(q)) : g.moveTo(...P(q))));
        g.stroke();
        g.setLineDash([]);
        for (const q of pts) {
          g.beginPath();
          g.arc(...P(q), width + 1, 0, 2 * Math.PI);
          g.fill();
        }
      }
      if (!known.length) {
        g.fillStyle = C.axis;
        g.textAlign = 'center';
        g.fillText('no joint data', cx, cy + 24);
      }
    }
  }

  function draw() {
    if (dirty) {
      dirty = false;
      plot('plot-q', JOINTS.map((name, j) => ({
        label: name,
        series: [
          { colour: C.follower, get: at('follower_deg', j), width: 2 },
          { colour: C.leader, get: at('leader_deg', j), dash: [5, 3] },
        ],
      })), 'deg', 1);
      plot('plot-e', [{ series: JOINTS.map((_, j) => ({ colour: C.j[j], get: at('error_deg', j) })) }], 'deg', 0.5);
      plot('plot-t', [{ series: JOINTS.map((_, j) => ({ colour: C.j[j], get: at('tau_e_nm', j) })) }], 'N·m', 2);
      sticks();
    }
    requestAnimationFrame(draw);
  }

  window.addEventListener('resize', () => (dirty = true));
  $('where').textContent = location.host;
  checkAccess();
  startStream();
  requestAnimationFrame(draw);
})();
