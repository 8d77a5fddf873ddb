// ehps-rig station: the pages' one script. Every text from the rig goes in as textContent
// (never as HTML); every action is a POST of JSON with the session's CSRF token.
"use strict";
const page = document.body.dataset.page;
let ME = null;

function el(tag, attrs, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k === "text") e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const k of kids) e.append(k);
  return e;
}

async function api(path, body) {
  const opts = body === undefined ? {} : {
    method: "POST", body: JSON.stringify(body),
    headers: {"Content-Type": "application/json", "X-CSRF-Token": ME ? ME.csrf : ""}};
  const r = await fetch(path, opts);
  if (r.status === 401 && page !== "login") { location.href = "/login"; throw new Error("log in"); }
  let data = {};
  try { data = await r.json(); } catch (e) { data = {ok: false, error: `HTTP ${r.status}`}; }
  data._status = r.status;
  return data;
}

function fmt(v, digits) {
  if (v === null || v === undefined) return "—";
  if (typeof v !== "number" || Number.isInteger(v)) return String(v);
  const a = Math.abs(v);
  return a !== 0 && (a < 1e-3 || a >= 1e6) ? v.toExponential(3) : v.toFixed(digits ?? 3);
}

// whether a node already shows what `value` would make of it (then it is left alone: a page
// that rebuilds nothing 4 times a second stays still under the operator's eye)
function unchanged(node, value) {
  const key = JSON.stringify(value);
  if (node.dataset.shown === key) return true;
  node.dataset.shown = key;
  return false;
}

function percent(x) { return x === null || x === undefined ? "—" : `${(100 * x).toFixed(1)} %`; }

// -- the frame of every page -------------------------------------------------------------
const PAGES = [["bench", "Bench"], ["test", "Test"], ["history", "History"]];

async function frame() {
  // the bar at the top of every page: the station, the pages, who is logged in, the link
  document.querySelector("header.top").replaceChildren(
    el("span", {class: "brand"}, "ehps-rig station ", el("b", {id: "station-name"})),
    el("nav", {}, ...PAGES.map(([p, label]) => el("a", {href: `/${p}`, "data-nav": p, text: label}))),
    el("span", {class: "who"}, el("span", {id: "who"}), " ", el("button", {id: "logout", class: "small", text: "Log out"})),
    el("span", {id: "link", class: "link", title: "the live connection to the station", hidden: ""}));
  ME = await api("/api/me");
  document.getElementById("station-name").textContent = ME.station;
  document.getElementById("who").textContent = `${ME.user} (${ME.role})`;
  for (const a of document.querySelectorAll("[data-nav]"))
    if (a.dataset.nav === page) a.classList.add("here");
  document.getElementById("logout").onclick = async () => {
    await api("/api/logout", {}); location.href = "/login"; };
}

function live(onState) {
  const link = document.getElementById("link");
  link.hidden = false;
  let delay = 500;
  function connect() {
    const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/live`);
    ws.onopen = () => { link.className = "link up"; delay = 500; };
    ws.onmessage = (m) => onState(JSON.parse(m.data));
    ws.onclose = () => { link.className = "link down"; setTimeout(connect, delay);
                         delay = Math.min(5000, delay * 2); };
  }
  connect();
}

// -- login -------------------------------------------------------------------------------
if (page === "login") {
  document.getElementById("login-form").onsubmit = async (ev) => {
    ev.preventDefault();
    const r = await api("/api/login", {user: document.getElementById("user").value,
                                       password: document.getElementById("password").value});
    if (r.ok) location.href = "/bench";
    else document.getElementById("login-error").textContent = r.error;
  };
}

// -- bench -------------------------------------------------------------------------------
const LAMPS = {estop: "E-stop", enable: "Enable switch"};
function benchPage() {
  const cards = {};
  function card(b) {
    if (cards[b.name]) return cards[b.name];
    const node = document.getElementById("bench-card").content.firstElementChild.cloneNode(true);
    node.id = `bench-${b.name}`;
    node.querySelector(".bench-name").textContent = b.name + (b.sim ? " (simulated plant)" : "");
    const f = (name) => node.querySelector(`[data-field="${name}"]`);
    for (const btn of node.querySelectorAll("button[data-word]")) {
      const word = btn.dataset.word;
      btn.disabled = !ME.rights.includes(word);
      if (btn.disabled) btn.title = `a ${ME.role} may not ${word}`;
      btn.onclick = async () => {
        f("reply").textContent = `${word}…`;
        const r = await api(`/api/benches/${encodeURIComponent(b.name)}/${word}`, {});
        f("reply").className = "reply" + (r.ok ? "" : " refused");
        let hint = "";
        if (!r.ok && word === "enable" && r.state === "safe") hint = " — press Reset once the cause is cleared";
        f("reply").textContent = r.ok ? `${word}: done` : `${word}: ${r.refused ? "refused: " + r.refused : r.error}${hint}`;
        // the answer stands until the rig's state moves on from the one it left
        cards[b.name].replyState = r.state;
        cards[b.name].replySeen = false;
      };
    }
    document.getElementById("benches").append(node);
    cards[b.name] = {node, f, plots: {}, data: null, names: ""};
    return cards[b.name];
  }
  function plots(c, b) {
    const names = b.series.map((s) => s.name).join(",");
    if (names !== c.names) {
      c.f("plots").replaceChildren();
      c.plots = {}; c.names = names;
      c.data = [[], ...b.series.map(() => [])];
      b.series.forEach((s, i) => {
        const box = el("div", {class: "plot", "data-signal": s.name});
        const title = el("div", {class: "title"}, `${s.label} [${s.unit || "1"}] `, el("b"));
        box.append(title);
        c.f("plots").append(box);
        const u = new uPlot({width: 300, height: 130, legend: {show: false},
                             cursor: {show: false}, scales: {x: {time: true}},
                             axes: [{size: 28}, {size: 64}],
                             series: [{}, {stroke: "#1d5fa8", width: 1.5}]},
                            [[], []], box);
        c.plots[s.name] = {u, i: i + 1, value: title.querySelector("b")};
      });
    }
    for (const p of b.points) {
      c.data[0].push(p[0]);
      for (let i = 1; i < p.length; i++) c.data[i].push(p[i]);
    }
    const cut = c.data[0].length - 300;
    if (cut > 0) c.data = c.data.map((a) => a.slice(cut));
    for (const p of Object.values(c.plots)) {
      p.u.setData([c.data[0], c.data[p.i]]);
      const v = c.data[p.i][c.data[p.i].length - 1];
      p.value.textContent = v === undefined ? "" : fmt(v, 2);
    }
  }
  live((s) => {
    for (const b of Object.values(s.benches)) {
      const c = card(b), st = b.status, f = c.f;
      const state = st.daemon === "answers" ? st.state : "absent";
      // an answer stands until the rig has been in the state it left and moved on (a page
      // a poll behind the answer does not clear it)
      if (c.replyState !== undefined) {
        if (state === c.replyState) c.replySeen = true;
        else if (c.replySeen) { f("reply").textContent = ""; c.replyState = undefined; }
      }
      for (const btn of c.node.querySelectorAll("button[data-word]"))
        btn.disabled = state === "absent" || !ME.rights.includes(btn.dataset.word);
      f("state").className = `state ${state}`;
      f("state").textContent = state === "absent" ? "no daemon" : state.toUpperCase();
      f("why").textContent = state === "absent" ? (st.error || "")
        : state === "safe" ? `latched: ${st.safe_reason || "?"}` : "";
      if (!unchanged(f("lamps"), [st.daemon, st.bench_io])) {
        f("lamps").replaceChildren(...Object.entries(st.bench_io || {}).map(([k, v]) =>
          el("li", {class: v, "data-input": k, text: `${LAMPS[k] || k.replaceAll("_", " ")}: ${v}`})));
        if (st.daemon === "answers" && !st.bench_io)
          f("lamps").replaceChildren(el("li", {text: "none on this bench (waived)"}));
      }
      const kinds = Object.entries(st.faults_by_kind || {});
      if (!unchanged(f("faults"), [state, kinds]))
        f("faults").replaceChildren(...(kinds.length ? kinds.map(([k, n]) =>
          el("tr", {}, el("td", {text: k}), el("td", {class: "num", text: n})))
          : [el("tr", {}, el("td", {text: state === "absent" ? "—" : "none"}))]));
      f("log").textContent = st.log || "—";
      const cal = st.calibration || {};
      f("calibration").textContent = cal.file ? `${cal.file}, valid until ${cal.valid_until_utc}`
        : (st.daemon === "answers" ? "none in force" : "—");
      f("calibration").className = cal.stale ? "stale" : "";
      if (cal.stale) f("calibration").textContent += ` (STALE: ${cal.stale})`;
      f("loop").textContent = st.daemon === "answers"
        ? `${st.cycles} cycles, ${st.overruns} skipped deadline${st.overruns === 1 ? "" : "s"}, ` +
          `${st.faults} fault${st.faults === 1 ? "" : "s"}` : "—";
      plots(c, b);
    }
  });
}

// -- test --------------------------------------------------------------------------------
function testPage() {
  const benchSel = document.getElementById("bench"), planSel = document.getElementById("plan");
  for (const b of ME.benches) benchSel.append(el("option", {value: b.name, text: b.name + (b.sim ? " (simulated plant)" : "")}));
  function plans() {
    const b = ME.benches.find((x) => x.name === benchSel.value);
    planSel.replaceChildren(...(b ? b.plans : []).map((p) => el("option", {value: p, text: p})));
  }
  benchSel.onchange = plans; plans();
  document.getElementById("dry-run-label").hidden = !ME.rights.includes("dry_run");
  document.getElementById("start").disabled = !ME.rights.includes("run");
  const dut = document.getElementById("dut");
  dut.focus();
  document.getElementById("start-form").onsubmit = async (ev) => {
    ev.preventDefault();           // a scanner types the serial and Enter: this
    const r = await api("/api/test/start", {bench: benchSel.value, plan: planSel.value,
      dut: dut.value.trim(), rework: document.getElementById("rework").value || null,
      dry_run: document.getElementById("dry-run").checked});
    document.getElementById("start-error").textContent = r.ok ? "" : r.error;
  };
  let shown = null, events = [];
  function answer(a) {
    return async () => {
      const p = shown && shown.prompt;
      if (!p) return;
      const r = await api("/api/test/answer", {bench: shown.bench, prompt: p.prompt, answer: a});
      if (!r.ok) document.getElementById("start-error").textContent = r.error;
    };
  }
  document.getElementById("prompt-done").onclick = answer("done");
  document.getElementById("prompt-abort").onclick = answer("abort");
  document.getElementById("abort").onclick = async () => {
    if (shown) await api("/api/test/abort", {bench: shown.bench});
  };
  live((s) => {
    const run = s.runs[benchSel.value];
    if (!run) return;
    if (!shown || shown.id !== run.id) events = [];
    events = events.concat(run.events);
    shown = run;
    if (!unchanged(document.getElementById("run-card"),
                   [run.id, events.length, run.active, run.prompt, run.console]))
      render(run, events);
  });
  function render(run, evs) {
    document.getElementById("run-card").hidden = false;
    // the next unit's serial once this run has ended; none while it runs
    const start = document.getElementById("start-card");
    if (start.hidden !== run.active) {
      start.hidden = run.active;
      if (!run.active) dut.value = "";
      document.getElementById("start-error").textContent = "";
    }
    if (!run.active) dut.focus();
    const plan = evs.find((e) => e.event === "plan");
    document.getElementById("run-title").textContent = plan
      ? `${plan.plan} — unit ${plan.dut}` : `run ${run.id} starting…`;
    document.getElementById("run-facts").textContent = plan
      ? `operator ${plan.operator} · station ${plan.station} · run ${plan.run_id}` +
        (plan.sim ? " · on the simulated plant" : "") : "";
    const verdict = evs.find((e) => e.event === "verdict");
    // nothing to abort once the verdict is in (the child is storing the run and exiting)
    const abort = document.getElementById("abort");
    abort.hidden = !run.active || !!verdict; abort.disabled = !ME.rights.includes("run");
    const state = {};
    for (const e of evs) {
      if (e.event === "step") state[e.index] = e.state === "running" ? "running"
        : (e.aborted ? "aborted" : e.error ? "error" : "measured");
      if (e.event === "prompt" && plan) {
        const i = plan.steps.findIndex((x) => x.name === e.step && state[x.index] === undefined);
        if (i >= 0) state[i] = "waiting for operator";
      }
    }
    if (plan) document.getElementById("steps").replaceChildren(...plan.steps.map((st, i) => {
      let s = state[i] || "waiting";
      if (verdict) s = verdict.steps[i] ? verdict.steps[i].outcome : s;
      return el("li", {"data-step": i}, el("span", {class: `badge ${s.replaceAll(" ", "-")}`, text: s}),
                `${st.name} `, el("small", {text: `(${st.kind}, ${fmt(st.duration_s, 1)} s)`}));
    }));
    const pr = document.getElementById("prompt");
    pr.hidden = !run.prompt || !run.active;
    if (run.prompt) {
      document.getElementById("prompt-step").textContent = `step: ${run.prompt.step}`;
      document.getElementById("prompt-text").textContent = run.prompt.instruction;
      document.getElementById("prompt-done").disabled = !ME.rights.includes("run");
      document.getElementById("prompt-abort").disabled = !ME.rights.includes("run");
    }
    document.getElementById("measures").replaceChildren(...evs.filter((e) => e.event === "measure").map((m) =>
      el("tr", {}, el("td", {text: plan ? plan.steps[m.index].name : m.index}), el("td", {text: m.key}),
         el("td", {class: "num", text: fmt(m.value)}), el("td", {text: m.unit || ""}),
         el("td", {text: m.limit_text}),
         el("td", {}, el("span", {class: `badge ${m.outcome || "error"}`, text: m.outcome || (m.reason || "none")}))))
    );
    const v = document.getElementById("verdict");
    v.hidden = !verdict;
    if (verdict) {
      v.className = `verdict ${verdict.verdict.replace("_with_deviation", "")}`;
      v.replaceChildren(verdict.text, el("a", {href: `/runs/${encodeURIComponent(run.id)}/report.html`,
                                              target: "_blank", id: "report-link", text: "open the report"}));
    } else if (!run.active) {
      v.hidden = false; v.className = "verdict error";
      v.textContent = `the run ended without a verdict (exit status ${run.exit_status}): see the console`;
    }
    document.getElementById("console").textContent = run.console.join("\n");
  }
}

// -- history -----------------------------------------------------------------------------
function historyPage() {
  let trendPlot = null;
  async function show() {
    const q = new URLSearchParams();
    const dut = document.getElementById("h-dut").value;
    if (dut) q.set("dut", dut);
    if (document.getElementById("h-station").checked) q.set("station", ME.station);
    const r = await api(`/api/history?${q}`);
    document.getElementById("history-error").textContent = r.error || "";
    if (!r.runs.length) {
      document.getElementById("runs").replaceChildren(el("tr", {}, el("td", {colspan: "10",
        text: dut ? `no runs of unit ${dut}` : "no runs yet"})));
    } else document.getElementById("runs").replaceChildren(...r.runs.map((x) => el("tr", {"data-run": x.run_id},
      el("td", {text: x.start_utc.replace("T", " ").slice(0, 19)}), el("td", {text: x.dut}),
      el("td", {text: x.plan_name}), el("td", {class: "num", text: x.attempt}), el("td", {text: x.station}),
      el("td", {text: x.operator}), el("td", {text: x.mode}),
      el("td", {}, el("span", {class: `badge ${x.verdict.replace("_with_deviation", "")}`, text: x.verdict})),
      el("td", {text: x.rework || ""}),
      el("td", {}, x.folder_name ? el("a", {href: `/runs/${x.folder_name}/report.html`, target: "_blank", text: "report"}) : ""))));
    document.getElementById("yield").replaceChildren(...r.yield.map((g) => el("tr", {},
      el("td", {text: g.day}), el("td", {text: g.plan}), el("td", {text: g.station}), el("td", {text: g.mode}),
      el("td", {class: "num", text: g.units}), el("td", {class: "num", text: percent(g.first_pass_yield)}),
      el("td", {class: "num", text: percent(g.final_yield)}), el("td", {class: "num", text: percent(g.first_run_yield)}),
      el("td", {class: "num", text: g.retested}))));
    const sel = document.getElementById("measure");
    if (!sel.options.length) sel.replaceChildren(...r.measures.map((m) => el("option", {value: m, text: m})));
  }
  async function trend() {
    const m = document.getElementById("measure").value;
    if (!m) return;
    const r = await api(`/api/trend?measure=${encodeURIComponent(m)}`);
    const facts = document.getElementById("trend-facts");
    if (r.error) {
      facts.textContent = r.error;
      if (trendPlot) { trendPlot.destroy(); trendPlot = null; }
      return;
    }
    const seg = r.segments[r.segments.length - 1];
    facts.textContent = `${r.measure} [${r.unit || "1"}]: ${r.n} values, mean ${fmt(r.mean)}, sigma ${fmt(r.sigma)}` +
      (seg ? ` · last limits [${fmt(seg.lo)}, ${fmt(seg.hi)}]: Cpk ${fmt(seg.cpk)}, Ppk ${fmt(seg.ppk)}` +
             (seg.few ? " (fewer than 25 values: a first look, not a capability)" : "") : "");
    const x = r.points.map((p, i) => i + 1);
    const data = [x, r.points.map((p) => p.value), r.points.map((p) => p.lo), r.points.map((p) => p.hi)];
    const box = document.getElementById("trend-plot");
    if (trendPlot) trendPlot.destroy();
    // the y range holds every value and every limit, with a margin (one value, or every
    // value the same, still gets a band to be seen in)
    const ys = data.slice(1).flat().filter((v) => v !== null && v !== undefined);
    let lo = Math.min(...ys), hi = Math.max(...ys);
    const pad = hi > lo ? 0.1 * (hi - lo) : Math.max(1, Math.abs(hi) * 0.1);
    trendPlot = new uPlot({width: Math.min(1100, box.clientWidth || 900), height: 300,
      scales: {x: {time: false}, y: {range: () => [lo - pad, hi + pad]}},
      axes: [{label: "run", incrs: [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000]},
             {label: r.unit || ""}],
      series: [{label: "run"},
               {label: r.measure, stroke: "#1d5fa8", width: 0, points: {show: true, size: 7, fill: "#1d5fa8"}},
               {label: "lower limit", stroke: "#c62828", dash: [6, 4]},
               {label: "upper limit", stroke: "#c62828", dash: [6, 4]}]}, data, box);
  }
  document.getElementById("history-form").onsubmit = (ev) => { ev.preventDefault(); show(); };
  document.getElementById("trend-form").onsubmit = (ev) => { ev.preventDefault(); trend(); };
  show().then(trend);
}

if (page !== "login") {
  frame().then(() => {
    if (page === "bench") benchPage();
    else if (page === "test") testPage();
    else if (page === "history") historyPage();
  });
}
