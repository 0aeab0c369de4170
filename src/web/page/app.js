// The gestured page: one WebSocket speaking the line protocol (proto/PROTOCOL.md), one JSON
// object per frame. Everything shown comes from replies and pushes; nothing is computed
// here that the server decides.
"use strict";

const WINDOW_MS = 10000;       // stream time shown in each plot
const FEED_MAX = 60;           // feed items kept
const EXAMPLES_SHOWN = 12;     // example plots per opened gesture
const TOPICS = ["classified", "query", "learned", "action", "bank", "signal"];

const $ = (sel, root = document) => root.querySelector(sel);
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") e.className = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(e.dataset, v);
    else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) {
    if (c !== null && c !== undefined) e.append(c instanceof Node ? c : String(c));
  }
  return e;
}
const fmtV = (v) => (v === null || v === undefined ? "—" : v.toFixed(2));
const clock = (ms) => new Date(ms).toLocaleTimeString();

// ---- Connection -------------------------------------------------------------------------

const conn = {
  ws: null,
  nextId: 1,
  waiting: new Map(),  // request id -> {resolve, reject}
  retryMs: 500,
  ready: false,
  refused: false,      // the token was refused: wait for the person to give another
};

function token() {
  return sessionStorage.getItem("gestured-token") || "";
}

// A token in the address's fragment (#token=...) never reaches the server's logs.
(function tokenFromFragment() {
  const m = location.hash.match(/token=([^&]+)/);
  if (m) {
    sessionStorage.setItem("gestured-token", decodeURIComponent(m[1]));
    history.replaceState(null, "", location.pathname + location.search);
  }
})();

function setStatus(kind, text) {
  const s = $("#status");
  s.className = "status " + kind;
  s.textContent = text;
}

function notice(text, bad = true) {
  const n = $("#notice");
  n.textContent = text;
  n.className = bad ? "bad" : "good";
  clearTimeout(notice.timer);
  if (!bad) notice.timer = setTimeout(() => { n.textContent = ""; }, 4000);
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${scheme}//${location.host}/ws`);
  conn.ws = ws;
  conn.ready = false;
  setStatus("connecting", "connecting…");
  ws.onmessage = (ev) => {
    let m;
    try { m = JSON.parse(ev.data); } catch { return; }
    onMessage(m);
  };
  ws.onclose = () => {
    conn.ready = false;
    for (const w of conn.waiting.values()) w.reject({ code: "closed", message: "the connection closed" });
    conn.waiting.clear();
    if (conn.refused) return;
    setStatus("down", `disconnected; retrying in ${(conn.retryMs / 1000).toFixed(1)} s`);
    setTimeout(connect, conn.retryMs);
    conn.retryMs = Math.min(conn.retryMs * 2, 5000);
  };
}

function send(obj) {
  if (conn.ws && conn.ws.readyState === WebSocket.OPEN) conn.ws.send(JSON.stringify(obj));
}

// A request with an id; resolves with its ok, rejects with its error.
function request(obj) {
  const id = "w" + conn.nextId++;
  return new Promise((resolve, reject) => {
    conn.waiting.set(id, { resolve, reject });
    send({ ...obj, id });
  });
}

// Requests from the person: errors are shown, not thrown.
async function act(obj, done) {
  try {
    const r = await request(obj);
    if (done) notice(done(r), false);
    return r;
  } catch (e) {
    notice(`${obj.type}: ${e.message} (${e.code})`);
    return null;
  }
}

async function onHello(hello) {
  state.channels = hello.channels;
  const reply = { type: "hello", proto: 1, role: "client", name: "web" };
  if (hello.auth_required) {
    if (!token()) {
      askToken("This server needs its token.");
      conn.refused = true;
      conn.ws.close();
      return;
    }
    reply.token = token();
  }
  try {
    await request(reply);
    await request({ type: "subscribe", topics: TOPICS });
  } catch (e) {
    return; // the error that closes the connection says why (onMessage)
  }
  conn.ready = true;
  conn.retryMs = 500;
  $("#token-form").hidden = true;
  setStatus("up", `connected · ${hello.channels} channels`);
  await loadBank();
  refreshStats();
}

function askToken(why) {
  setStatus("down", why);
  const f = $("#token-form");
  f.hidden = false;
  $("#token").focus();
}

$("#token-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  sessionStorage.setItem("gestured-token", $("#token").value);
  conn.refused = false;
  conn.retryMs = 500;
  connect();
});

function onMessage(m) {
  if (m.seq !== undefined && m.type !== "signal") refreshSoon();
  if (m.type === "hello") return void onHello(m);
  if (m.re !== undefined && conn.waiting.has(m.re)) {
    const w = conn.waiting.get(m.re);
    conn.waiting.delete(m.re);
    if (m.type === "error") w.reject(m); else w.resolve(m);
    if (!(m.type === "error" && m.fatal)) return;
  }
  if (m.type === "error") {
    if (m.fatal && m.code === "unauthorized") {
      conn.refused = true;
      sessionStorage.removeItem("gestured-token");
      askToken(`Refused: ${m.message}. Give the server's token.`);
    } else if (m.fatal) {
      setStatus("down", `closed by the server: ${m.message} (${m.code})`);
    } else {
      notice(`${m.message} (${m.code})`);
    }
    return;
  }
  const handler = PUSHES[m.type];
  if (handler) handler(m);
}

// ---- State ------------------------------------------------------------------------------

const state = {
  channels: 0,
  streams: new Map(),   // name -> {t: [], v: [], segments: [], canvas, dirty}
  gestures: new Map(),  // name -> {summary, curve: [{examples, v}], open, node}
  queries: new Map(),   // qid -> feed node
};

const PUSHES = {
  signal(m) {
    const s = stream(m.stream);
    s.pushes += 1;
    for (let i = 0; i < m.t_ms.length; i++) {
      if (s.t.length && m.t_ms[i] < s.t[s.t.length - 1]) {
        // The stream's clock began again (its collector restarted): only the segments
        // announced since the last signal push lie on the new clock.
        s.t = []; s.v = [];
        s.segments = s.segments.filter((g) => g.pushes === s.pushes - 1);
      }
      s.t.push(m.t_ms[i]);
      s.v.push(m.values[i]);
    }
    const from = s.t[s.t.length - 1] - WINDOW_MS;
    let cut = 0;
    while (cut < s.t.length && s.t[cut] < from) cut++;
    if (cut) { s.t.splice(0, cut); s.v.splice(0, cut); }
    s.segments = s.segments.filter((g) => g.end_ms >= from);
    s.dirty = true;
  },
  classified(m) {
    if (m.span) {
      const s = stream(m.stream);
      s.segments.push({ ...m.span, gesture: m.gesture, decision: m.decision, v: m.v, pushes: s.pushes });
      s.dirty = true;
    }
    if (m.gesture && m.v !== null) {
      const g = state.gestures.get(m.gesture);
      if (g) { g.curve.push({ examples: g.summary.examples, v: m.v }); drawCurve(g); }
    }
    if (m.qid) return; // the query that follows is the item to answer
    addFeed(classifiedItem(m));
  },
  query(m) {
    const item = queryItem(m);
    state.queries.set(m.qid, item);
    addFeed(item);
  },
  learned(m) {
    const how = { named: "named", confirmed: "confirmed", corrected: "corrected", auto: "learned from its recognition" }[m.origin] || m.origin;
    addFeed(el("li", { class: "learned" },
      el("b", {}, m.gesture), ` ${how}: ${m.examples} example${m.examples === 1 ? "" : "s"}${m.created ? ", new" : ""} (trained in ${m.train_ms.toFixed(1)} ms)`));
    loadBank();
  },
  drift(m) {
    addFeed(el("li", { class: "drift" }, `drift safeguard on `, el("b", {}, m.gesture), `: ${m.dropped} automatic examples dropped`));
    loadBank();
  },
  bank(m) {
    if (m.event === "renamed" && state.gestures.has(m.gesture)) {
      const g = state.gestures.get(m.gesture);
      state.gestures.delete(m.gesture);
      state.gestures.set(m.to, g);
    }
    addFeed(el("li", { class: "bank" }, `${m.gesture} ${m.event}${m.to ? " to " + m.to : ""}`));
    loadBank();
  },
  action(m) {
    addAction(el("li", { class: "action" }, clock(Date.now()), " ", el("b", {}, m.gesture), " → ",
      el("code", {}, m.action.command), m.action.target ? ` to ${m.action.target}` : ""));
  },
  action_failed(m) {
    addAction(el("li", { class: "action failed" }, clock(Date.now()), " ", el("b", {}, m.gesture), " → ",
      el("code", {}, m.command), ` not delivered${m.target ? " to " + m.target : ""}: ${m.reason}`));
  },
};

function stream(name) {
  let s = state.streams.get(name);
  if (!s) {
    const empty = $("#streams .empty");
    if (empty) empty.remove();
    const canvas = el("canvas", { class: "signal", width: 900, height: 180 });
    const card = el("div", { class: "stream", dataset: { stream: name } },
      el("h3", {}, name, " ", el("button", { class: "small undo", title: "Take back this stream's newest recognition", onclick: () => undo(name) }, "undo last")),
      canvas);
    $("#streams").append(card);
    s = { t: [], v: [], segments: [], pushes: 0, canvas, dirty: true };
    state.streams.set(name, s);
  }
  return s;
}

// ---- Feed -------------------------------------------------------------------------------

function addFeed(item) {
  const feed = $("#feed");
  feed.prepend(item);
  while (feed.children.length > FEED_MAX) {
    const last = feed.lastChild;
    if (last.dataset.qid) state.queries.delete(last.dataset.qid);
    last.remove();
  }
}

function addAction(item) {
  const list = $("#actions");
  const empty = $("#actions .empty");
  if (empty) empty.remove();
  list.prepend(item);
  while (list.children.length > FEED_MAX) list.lastChild.remove();
}

function candidates(m) {
  return el("span", { class: "candidates" },
    m.candidates.map((c) => el("span", { class: "candidate" }, `${c.gesture} ${c.score.toFixed(1)}`)));
}

function classifiedItem(m) {
  return el("li", { class: "classified " + m.decision, dataset: { decision: m.decision, stream: m.stream } },
    el("span", { class: "decision" }, m.decision), " ",
    el("b", { class: "gesture" }, m.gesture || "?"), ` on ${m.stream} · V ${fmtV(m.v)} `,
    el("button", { class: "small undo", onclick: () => undo(m.stream) }, "undo"),
    el("div", { class: "detail" }, candidates(m)));
}

function queryItem(m) {
  const name = el("input", { class: "label", placeholder: "its name", "aria-label": "gesture name", size: 12 });
  const command = el("input", { class: "command", placeholder: "action (optional)", "aria-label": "action command", size: 14 });
  const status = el("div", { class: "answer" });
  const buttons = [];
  const answer = async (obj, what) => {
    buttons.forEach((b) => { b.disabled = true; });
    const r = await act(obj);
    if (r) {
      item.classList.add("answered");
      status.textContent = `${what}: ${r.gesture} has ${r.examples} example${r.examples === 1 ? "" : "s"}`;
    } else {
      buttons.forEach((b) => { b.disabled = false; });
    }
  };
  if (m.best) {
    buttons.push(el("button", { class: "confirm", onclick: () => answer({ type: "confirm", qid: m.qid }, "confirmed") }, `Yes, ${m.best}`));
  }
  for (const c of m.candidates) {
    if (c.gesture === m.best) continue;
    buttons.push(el("button", { class: "correct", dataset: { gesture: c.gesture },
      onclick: () => answer({ type: "correct", qid: m.qid, label: c.gesture }, "corrected") }, c.gesture));
  }
  const teach = () => {
    const label = name.value.trim();
    if (!label) { name.focus(); return; }
    if (state.gestures.has(label)) return answer({ type: "correct", qid: m.qid, label }, "corrected");
    const obj = { type: "new", qid: m.qid, label };
    if (command.value.trim()) obj.action = { command: command.value.trim() };
    return answer(obj, "taught");
  };
  name.addEventListener("keydown", (ev) => { if (ev.key === "Enter") teach(); });
  const teachButton = el("button", { class: "teach", onclick: teach }, "Teach");
  buttons.push(teachButton);
  const item = el("li", { class: "query " + m.reason, dataset: { qid: m.qid, stream: m.stream } },
    el("span", { class: "decision" }, m.reason === "unknown" ? "unknown: what was it?" : "ambiguous: which was it?"),
    ` on ${m.stream}` + (m.best ? ` · best guess ${m.best}` : ""),
    el("div", { class: "detail" }, candidates(m)),
    el("div", { class: "buttons" }, buttons.filter((b) => b !== teachButton), name, command, teachButton),
    status);
  setTimeout(() => {
    if (!item.classList.contains("answered")) { item.classList.add("expired"); status.textContent = "expired"; buttons.forEach((b) => { b.disabled = true; }); }
  }, m.expires_s * 1000);
  return item;
}

async function undo(streamName) {
  await act({ type: "undo", stream: streamName },
    (r) => `undone on ${r.stream}: ${r.gesture} (${r.restored})`);
}

// ---- Bank -------------------------------------------------------------------------------

let loading = null;
async function loadBank() {
  if (loading) { loading.again = true; return; }
  loading = { again: false };
  try {
    const seen = new Set();
    let offset = 0;
    while (offset !== null) {
      const r = await request({ type: "list", offset });
      for (const s of r.gestures) {
        seen.add(s.name);
        let g = state.gestures.get(s.name);
        if (!g) { g = { summary: s, curve: [], open: false, node: null }; state.gestures.set(s.name, g); }
        g.summary = s;
      }
      offset = r.next;
    }
    for (const name of [...state.gestures.keys()]) if (!seen.has(name)) state.gestures.delete(name);
    renderBank();
  } catch (e) {
    // closed meanwhile: the next connection loads it again
  } finally {
    const again = loading.again;
    loading = null;
    if (again) loadBank();
  }
}

// Cards are made once per gesture and updated in place, so that a re-render never loses
// what the person is typing or the button they are about to press.
function renderBank() {
  const bank = $("#bank");
  $("#bank-count").textContent = state.gestures.size ? `${state.gestures.size} known` : "";
  if (!state.gestures.size) {
    bank.replaceChildren(el("p", { class: "empty" }, "No gesture taught yet: perform one and name it when asked."));
    return;
  }
  const empty = $("#bank .empty");
  if (empty) empty.remove();
  const names = [...state.gestures.keys()].sort();
  for (const node of [...bank.children]) {
    if (!state.gestures.has(node.dataset.name) || state.gestures.get(node.dataset.name).node !== node) node.remove();
  }
  names.forEach((name, i) => {
    const g = state.gestures.get(name);
    if (!g.node || g.node.dataset.name !== name) g.node = gestureCard(name, g);
    updateCard(name, g);
    if (bank.children[i] !== g.node) bank.insertBefore(g.node, bank.children[i] || null);
  });
}

function gestureCard(name, g) {
  const field = el("input", { class: "edit", placeholder: "new name or action", "aria-label": "new name or action command", size: 14 });
  let deleting = false;
  const del = el("button", { class: "small danger", onclick: () => {
    if (!deleting) { deleting = true; del.textContent = "sure?"; return; }
    act({ type: "delete", gesture: name }, () => `deleted ${name}`);
  } }, "delete");
  const examples = el("div", { class: "examples" });
  const curve = el("canvas", { class: "curve", width: 240, height: 90, title: "V at each recognition against the examples the gesture had then (the paper's Figure 3)" });
  const toggle = el("button", { class: "small toggle", "aria-label": "show examples", onclick: () => {
    g.open = !g.open;
    g.shownExamples = null;
    updateCard(name, g);
  } }, "▸");
  const card = el("div", { class: "gesture", dataset: { name } },
    el("div", { class: "row" }, toggle, el("b", { class: "name" }, name), el("span", { class: "count" }),
      el("code", { class: "bound" })),
    el("div", { class: "tools" }, field,
      el("button", { class: "small", onclick: () => field.value.trim() && act({ type: "rename", from: name, to: field.value.trim() }, (r) => `renamed to ${r.gesture}`) }, "rename"),
      el("button", { class: "small", onclick: () => field.value.trim() && act({ type: "bind", gesture: name, action: { command: field.value.trim() } }, () => `${name} bound`) }, "bind"),
      el("button", { class: "small unbind", onclick: () => act({ type: "unbind", gesture: name }, () => `${name} unbound`) }, "unbind"),
      del),
    curve, examples);
  g.canvas = curve;
  g.parts = { toggle, examples };
  return card;
}

function updateCard(name, g) {
  const s = g.summary, card = g.node;
  $(".count", card).textContent = ` ${s.examples} example${s.examples === 1 ? "" : "s"} · ${s.states} states`;
  const bound = $(".bound", card);
  bound.textContent = s.action ? s.action.command : "";
  bound.hidden = !s.action;
  $(".unbind", card).hidden = !s.action;
  card.classList.toggle("open", g.open);
  g.parts.toggle.textContent = g.open ? "▾" : "▸";
  g.parts.examples.hidden = !g.open;
  if (g.open && g.shownExamples !== s.examples) {
    g.shownExamples = s.examples;
    loadExamples(name, g.parts.examples);
  }
  drawCurve(g);
}

async function loadExamples(name, box) {
  let shown;
  try {
    const r = await request({ type: "show", gesture: name });
    const total = r.examples_total;
    // The newest examples: the last page's tail.
    let list = r.examples;
    if (r.next !== null) list = (await request({ type: "show", gesture: name, offset: Math.max(0, total - EXAMPLES_SHOWN) })).examples;
    shown = list.slice(-EXAMPLES_SHOWN);
  } catch (e) { return; }
  box.replaceChildren(...shown.map((x) => {
    const c = el("canvas", { class: "example-plot", width: 160, height: 60 });
    const figure = el("figure", { class: "example", dataset: { id: x.id } }, c,
      el("figcaption", {}, `#${x.id} ${x.origin}, ${clock(x.added_ms)} `,
        el("button", { class: "small danger", title: "remove this example and retrain", onclick: () =>
          act({ type: "remove_example", gesture: name, example: x.id }, (r) => `example ${r.removed} removed; ${r.examples} left`) }, "✕")));
    request({ type: "example", gesture: name, example: x.id, points: 80 })
      .then((e) => drawLines(c, e.t_ms, e.values, []))
      .catch(() => {});
    return figure;
  }));
}

// ---- Plots ------------------------------------------------------------------------------

const DECISION_COLOURS = { certain: "rgba(46,160,67,0.22)", ambiguous: "rgba(219,150,0,0.25)", unknown: "rgba(200,60,60,0.2)" };

function hue(i, n) { return `hsl(${Math.round((360 * i) / Math.max(n, 1))},65%,45%)`; }

// Channels as lines over t, on one scale; `segments` shaded behind them.
function drawLines(canvas, t, v, segments, t0, t1) {
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  if (!t.length) return;
  if (t0 === undefined) { t0 = t[0]; t1 = Math.max(t[t.length - 1], t0 + 1); }
  let lo = Infinity, hi = -Infinity;
  for (const row of v) for (const x of row) { if (x < lo) lo = x; if (x > hi) hi = x; }
  if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
  const pad = 18;
  const X = (tm) => ((tm - t0) / (t1 - t0)) * W;
  const Y = (x) => H - 4 - ((x - lo) / (hi - lo)) * (H - pad - 8);
  ctx.font = "12px system-ui, sans-serif";
  for (const g of segments) {
    const x0 = Math.max(0, X(g.start_ms)), x1 = Math.min(W, X(g.end_ms));
    if (x1 <= 0 || x0 >= W) continue;
    ctx.fillStyle = DECISION_COLOURS[g.decision] || "rgba(0,0,0,0.1)";
    ctx.fillRect(x0, 0, Math.max(2, x1 - x0), H);
    ctx.fillStyle = "#222";
    ctx.fillText(`${g.gesture || "?"} · ${g.decision} · V ${fmtV(g.v)}`, x0 + 3, 13);
  }
  const n = v[0].length;
  ctx.lineWidth = 1;
  for (let c = 0; c < n; c++) {
    ctx.strokeStyle = hue(c, n);
    ctx.beginPath();
    for (let i = 0; i < t.length; i++) {
      const x = X(t[i]), y = Y(v[i][c]);
      if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y);
    }
    ctx.stroke();
  }
}

function drawStreams() {
  for (const s of state.streams.values()) {
    if (!s.dirty) continue;
    s.dirty = false;
    const canvas = s.canvas;
    const width = Math.max(300, Math.round(canvas.clientWidth || 900));
    if (canvas.width !== width) canvas.width = width;
    const t1 = s.t.length ? s.t[s.t.length - 1] : 0;
    drawLines(canvas, s.t, s.v, s.segments, t1 - WINDOW_MS, t1);
  }
  requestAnimationFrame(drawStreams);
}

// V against examples: lower is surer; the dashed line is V = -1, where the server acts.
// Distinct gestures reach V of -100 and below, so the scale stops at V_FLOOR and points past
// it sit on the floor.
const V_FLOOR = -10;
function drawCurve(g) {
  const canvas = g.canvas;
  if (!canvas) return;
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  ctx.font = "11px system-ui, sans-serif";
  ctx.fillStyle = "#666";
  if (!g.curve.length) {
    ctx.fillText(state.gestures.size < 2 ? "V, the confidence, needs a second gesture" : "V appears here as it is recognised", 6, H / 2);
    return;
  }
  const xs = g.curve.map((p) => p.examples);
  const x0 = Math.min(...xs), x1 = Math.max(...xs, x0 + 1);
  const hi = Math.max(0.5, ...g.curve.map((p) => p.v));
  const X = (x) => 28 + ((x - x0) / (x1 - x0)) * (W - 36);
  const Y = (v) => 6 + ((hi - Math.max(v, V_FLOOR)) / (hi - V_FLOOR)) * (H - 22);
  ctx.strokeStyle = "#aaa";
  ctx.setLineDash([4, 3]);
  ctx.beginPath(); ctx.moveTo(28, Y(-1)); ctx.lineTo(W - 4, Y(-1)); ctx.stroke();
  ctx.setLineDash([]);
  ctx.fillText("-1", 4, Y(-1) + 4);
  ctx.fillText(`≤${V_FLOOR}`, 2, Y(V_FLOOR) + 4);
  ctx.fillText(`V by examples, ${x0} to ${x1}`, 28, H - 3);
  ctx.strokeStyle = "#1f6feb";
  ctx.fillStyle = "#1f6feb";
  ctx.beginPath();
  g.curve.forEach((p, i) => { const x = X(p.examples), y = Y(p.v); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
  ctx.stroke();
  for (const p of g.curve) { ctx.beginPath(); ctx.arc(X(p.examples), Y(p.v), 2.5, 0, 7); ctx.fill(); }
}

// ---- Stats ------------------------------------------------------------------------------

const SHOWN_STATS = [
  ["uptime_s", "up (s)", (x) => Math.round(x)], ["clients", "clients"], ["streams", "streams"],
  ["segmentation", "segmentation"], ["readings", "readings"], ["gestures_known", "gestures"],
  ["certain", "certain"], ["ambiguous", "ambiguous"], ["unknown", "unknown"],
  ["queries_open", "questions open"], ["learned", "examples learned"], ["auto_learned", "of them automatic"],
  ["actions", "actions"], ["actions_delivered", "delivered"], ["actions_failed", "failed"],
  ["storage_failed", "storage failed"],
];

// After a push the counters have moved: show them soon, once for a burst of pushes.
function refreshSoon() {
  clearTimeout(refreshStats.timer);
  refreshStats.timer = setTimeout(refreshStats, 300);
}

async function refreshStats() {
  if (conn.ready) {
    try {
      const s = await request({ type: "stats" });
      const dl = $("#stats");
      dl.replaceChildren(...SHOWN_STATS.filter(([k]) => k in s).flatMap(([k, label, f]) => [
        el("dt", {}, label), el("dd", { dataset: { stat: k }, class: k === "actions_failed" && s[k] > 0 ? "bad" : null },
          s[k] === null ? "—" : String(f ? f(s[k]) : s[k]))]));
      const { re, type, ...rest } = s;
      $("#stats-raw").textContent = JSON.stringify(rest, null, 1);
    } catch (e) { /* closed meanwhile */ }
  }
  clearTimeout(refreshStats.timer);
  refreshStats.timer = setTimeout(refreshStats, 2000);
}

connect();
requestAnimationFrame(drawStreams);
