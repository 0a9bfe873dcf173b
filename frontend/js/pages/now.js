// Now: the operator's situational picture of the network chosen in the header (its default:
// the service's default network), refreshed by itself (polling with back-off, no reload): a
// headline ("No overflow expected" only when no tank is at its fill limit or near its maximum,
// else "tank T1 at 99 % - overflow expected in 25 min"), the schematic with each tank's fill and
// state, the per-tank table (fill, trend, time to overflow expected and at the gamma-quantile,
// alarms), a timeline per tank, the settings in force and the history, the alarms (with
// Acknowledge for operate or write tokens), the newest plan and the form that makes one (on the
// same network), the ages of the data, the ingestions and the watched gateways' last contact.
// When the operations loop runs another network, the page says so. One GET /plans/latest per refresh (js/now/plan.js).
// Each new control step arrives at once on the event stream (GET /operations/events, followed
// with fetch: js/api.js followSteps) and refreshes the page; the polling stays as the fallback.
// The page draws no Plotly chart: the timelines are SVG updated in place (js/now/timeline.js),
// a timeline's "Interactive" button opens it in Plotly (loaded then, not before).

import { api, currentNetwork, followSteps } from '../api.js';
import { chartDiv } from '../charts/common.js';
import { h } from '../dom.js';
import { dateTime, parseTime } from '../format.js';
import { errorBox, loading, section } from '../ui.js';
import { headline, seriesPerTank, tankRows } from '../now/model.js';
import { agesPanel, alarmsPanel, historyPanel, learningPanel, settingsPanel, tankTable } from '../now/panels.js';
import { planForm, planSummary } from '../now/plan.js';
import { schematic } from '../now/schematic.js';
import { drawTimeline } from '../now/timeline.js';
import { useNetwork } from '../units.js';

export const title = 'Now';

const POLL_MS = 5000;
const MAX_POLL_MS = 60000;
const HOURS_BACK = 3;
const OPERATE = new Set(['operate', 'write']);

function box(id, title, note) {
  const body = h('div', { class: 'box-body', id: `${id}-body` });
  const s = section(title, note ? h('p', { class: 'note' }, note) : null, body);
  s.id = id;
  return { section: s, body };
}

/** The page's fixed frame: sections whose bodies each refresh replaces. */
function frame() {
  const parts = {
    status: h('p', { class: 'now-status muted', id: 'now-updated', role: 'status' }, 'Loading the situation…'),
    headline: h('div', { id: 'now-headline' }),
    schematic: box('now-map', 'Network'),
    tanks: box('now-tank-table', 'Tanks', 'Fill now from the newest observation (or the step’s estimate, marked). Time to overflow: from the step’s time until the plan’s expected volume, and its γ-quantile, reach the maximum (the alarm rule’s definition).'),
    timelines: box('now-timelines', 'Observed and planned', `The last ${HOURS_BACK} h of observations, the plan’s expectation with its band ahead (the step’s plan, else the newest plan), the maximum (dashed), the fill limit (dotted) and now. Point at a timeline to read its values; Interactive opens it for zooming.`),
    plan: box('now-plan', 'Newest plan'),
    form: box('now-plan-form', 'Make a new plan'),
    settings: box('now-settings', 'Settings in force'),
    alarms: box('now-alarms', 'Alarms'),
    history: box('now-history', 'History: steps, applied settings, overrides'),
    ages: box('now-data', 'Data: ages and ingestions'),
    learning: box('now-forecast-error', 'Forecast error: bias and spread by lead time'),
  };
  return parts;
}

async function load(st) {
  const net = st.network;
  // every request at once: the settings in force are the operations network's own answer
  // when the page shows that network on its first load (networkOf asked for it already), and
  // the observations' window starts 3 h before the service clock's time last seen (the
  // operations network's answer, or the previous refresh), else before the settings' `now`
  const home = st.home && st.home.network === net ? st.home : null;
  st.home = null;
  const currentP = home ? Promise.resolve(home) : api.operationsCurrent(net);
  let seen = st.lastNow || (st.homeNow ?? null);
  if (!seen) seen = (await currentP).now;
  const nowMs = seen ? parseTime(seen) : Date.now();
  const since = new Date(nowMs - HOURS_BACK * 3600 * 1000).toISOString();
  const [current, network, alarms, latest, obs, history, ingestions, newest] = await Promise.all([
    currentP,
    api.networkNamed(net),
    api.alarms(net, { limit: 200 }), // the active ones first, worst first
    api.observationsLatest(net),
    api.observations(net, { since, limit: 500 }),
    api.operationsHistory(net, { limit: 20 }),
    api.ingestions({ limit: 20 }).catch(() => ({ items: [] })),
    api.latestPlanOf(net),
  ]);
  useNetwork(network); // its display units, on every panel (units.js)
  // the step's plan: the newest plan as a rule (the loop's), else asked once and kept
  let plan = null;
  const id = current.plan_id;
  if (id && newest && newest.id === id) plan = newest;
  else if (id) {
    if (!st.plans.has(id)) st.plans.set(id, await api.plan(id).catch(() => null));
    plan = st.plans.get(id);
  }
  st.lastNow = current.now;
  return { current, network, alarms: alarms.items, latest, obs: obs.items, history, ingestions, plan, newest };
}

function drawHeadline(el, rows, d) {
  const { level, lines } = headline(rows, d.plan ? d.plan.horizon * d.plan.dt : null);
  const list = () => h('ul', { class: 'headline' }, lines.map((l) => h('li', { dataset: { tank: l.tank, level: l.level } }, l.text)));
  if (!d.plan) {
    el.replaceChildren(h('div', { class: `alert ${lines.length ? 'alert-warning' : 'alert-info'}`, dataset: { kind: 'no-plan', level } },
      h('strong', {}, 'No plan in force: '), 'no overflow can be judged ahead.', lines.length ? list() : null));
  } else if (level === 'ok') {
    el.replaceChildren(h('div', { class: 'alert alert-ok', dataset: { kind: 'ok', level } }, h('strong', {}, 'No overflow expected'), ` within the next ${Math.round((d.plan.horizon * d.plan.dt) / 60)} min`));
  } else {
    el.replaceChildren(h('div', { class: `alert alert-${level}`, role: 'alert', dataset: { kind: level === 'danger' ? 'overflow' : 'near', level } }, list()));
  }
}

async function paint(parts, d, st, ackFn) {
  const series = seriesPerTank(d.network, d.obs);
  const shown = d.plan || d.newest; // the schematic's spills and the timelines' plan
  const rows = tankRows({ network: d.network, current: d.current, plan: d.plan, alarms: d.alarms, latest: d.latest.items || [], series });
  drawHeadline(parts.headline, rows, d);
  parts.schematic.body.replaceChildren(schematic(d.network, rows, shown));
  parts.tanks.body.replaceChildren(tankTable(rows, d.plan ? d.plan.gamma : null));
  parts.settings.body.replaceChildren(...settingsPanel(d.current, d.newest, d.network));
  parts.alarms.body.replaceChildren(...alarmsPanel(d.alarms, ackFn));
  parts.history.body.replaceChildren(historyPanel(d.history));
  parts.ages.body.replaceChildren(...agesPanel(d.current, d.latest, d.ingestions));
  parts.learning.body.replaceChildren(...learningPanel(d.current));
  parts.plan.body.replaceChildren(...planSummary(d.newest, d.network, st.forecasts));
  if (st.chartsFor !== d.network.name) {
    st.chartsFor = d.network.name;
    st.charts = Object.fromEntries(d.network.tanks.map((t) => [t.name, chartDiv(`chart-now-${t.name}`, 'chart now-chart')]));
    parts.timelines.body.replaceChildren(h('div', { class: 'grid-timelines' }, Object.values(st.charts)));
  }
  // the boxes' widths read together (one layout), then the six SVGs written
  const widths = d.network.tanks.map((t) => st.charts[t.name].clientWidth);
  await Promise.all(d.network.tanks.map((t, i) => drawTimeline(st.charts[t.name], {
    tank: t.name, maxVolume: t.max_volume, points: series[t.name], plan: shown, now: d.current.now, width: widths[i],
    limitPct: rows[i].limit, // the fill limit of the tank's row: its alarm's, else the service's
  })));
  return rows;
}

/** The network the page shows: the header's choice, else the service's default; and a note
 *  when the operations loop runs another one (with a button that switches the header). */
async function networkOf() {
  const [list, home] = await Promise.all([api.networks(), api.operationsHome().catch(() => null)]);
  const chosen = currentNetwork();
  const fallback = (list.find((n) => n.default) || list[0] || {}).name || '';
  const net = chosen && list.some((n) => n.name === chosen) ? chosen : fallback;
  let note = null;
  if (home && home.network !== net && home.step_id !== null) {
    const go = h('button', { type: 'button', class: 'btn small', id: 'now-ops-switch' }, `Show ${home.network}`);
    go.addEventListener('click', () => {
      const sel = document.getElementById('network-select');
      if (!sel) return;
      sel.value = home.network;
      sel.dispatchEvent(new Event('change'));
    });
    note = h('div', { class: 'alert alert-info', id: 'now-ops-note', dataset: { opsNetwork: home.network } },
      h('strong', {}, `The operations loop runs network ${home.network}`),
      ` (its newest control step: ${dateTime(home.time)}); this page shows ${net}, the network chosen in the header. `, go);
  }
  return { net, note, home };
}

export async function render(root, ctx) {
  root.replaceChildren(h('h1', {}, 'Now'), loading());
  // no Plotly here: the timelines are light SVG (now/timeline.js); it loads on "Interactive"
  const mePromise = api.me().catch(() => null); // the scope: Acknowledge needs operate or write
  const [{ net, note, home }, fcPage] = await Promise.all([
    networkOf(),
    api.forecasts({ kind: 'inflow', limit: 100 }).catch(() => ({ items: [] })),
  ]);
  if (!ctx.alive()) return;
  const parts = frame();
  root.replaceChildren(
    h('h1', {}, 'Now'), parts.status, note || '', parts.headline, parts.schematic.section,
    h('div', { class: 'split now-split' }, parts.tanks.section, parts.settings.section),
    parts.alarms.section, parts.timelines.section, parts.plan.section, parts.form.section,
    parts.history.section, parts.ages.section, parts.learning.section,
  );
  const st = {
    network: net, forecasts: fcPage.items, plans: new Map(), charts: {}, chartsFor: null, busy: null, again: false, stream: null, last: null,
    form: false, delay: Number(ctx.params.get('poll')) || POLL_MS,
    home, homeNow: home ? home.now : null, lastNow: null,
  };
  const base = st.delay;
  const refresh = () => {
    if (st.busy) return st.busy;
    st.busy = (async () => {
      const t0 = performance.now();
      const [d, me] = await Promise.all([load(st), mePromise]);
      const canAck = me && OPERATE.has(me.scope);
      if (!ctx.alive()) return;
      const rows = await paint(parts, d, st, canAck ? ack : null);
      st.last = d;
      if (!st.form) {
        st.form = true; // built once: a refresh does not undo what is being typed
        parts.form.body.replaceChildren(...(me && me.scope === 'write'
          ? planForm(d.network, d.newest, rows, st.forecasts, ctx, () => refresh())
          : [h('p', { class: 'muted', id: 'plan-read-only' }, `Making a plan needs a token with the write scope; this token’s scope is ${me ? me.scope : 'unknown'}.`)]));
      }
      const ms = performance.now() - t0;
      parts.status.replaceChildren(`Updated ${dateTime(new Date().toISOString(), { seconds: true })} (wall) · network ${d.network.name} · ${d.current.time ? `step of ${dateTime(d.current.time)}` : 'no control step'} · ${st.stream === 'open' ? 'each new step at once (event stream), and ' : ''}refreshed every ${Math.round(st.delay / 1000)} s`);
      const stepNow = String(d.current.step_id ?? '');
      if (parts.status.dataset.stepId !== stepNow && parts.status.dataset.pushed !== stepNow) parts.status.dataset.shownAt = String(Date.now());
      Object.assign(parts.status.dataset, {
        stepId: String(d.current.step_id ?? ''), planId: String(d.newest ? d.newest.id : ''), network: d.network.name,
        renders: String(Number(parts.status.dataset.renders || 0) + 1), ms: ms.toFixed(1),
      });
    })().finally(() => {
      st.busy = null;
      if (st.again && ctx.alive()) { // a step arrived while this refresh was loading
        st.again = false;
        refresh().catch(() => {});
      }
    });
    return st.busy;
  };
  // each new step of the network at once (GET /operations/events); the polling below stays,
  // for what changes between steps and for when the stream is down
  // The event carries the step's settings: they are on the page at once (the settings in
  // force, the step in the status line), the rest of the picture follows with the refresh.
  const onStep = (ev) => {
    const id = String(ev.step_id);
    if (id === parts.status.dataset.stepId || id === parts.status.dataset.pushed) return;
    if (st.last && ev.network === st.last.network.name) {
      const current = {
        ...st.last.current,
        time: ev.time, valid_until: ev.valid_until, source: ev.source, settings: ev.settings,
        plan_id: ev.plan_id, step_id: ev.step_id, expired: false, warnings: [],
      };
      parts.settings.body.replaceChildren(...settingsPanel(current, st.last.newest, st.last.network));
      // data-step-id stays the step of the whole picture (set by the refresh); data-pushed
      // is the step whose settings are shown ahead of it, data-shown-at when (wall ms)
      Object.assign(parts.status.dataset, { pushed: id, shownAt: String(Date.now()) });
    }
    if (st.busy) st.again = true;
    else refresh().catch(() => {});
  };
  async function ack(alarm) {
    try {
      await api.acknowledgeAlarm(alarm.id);
    } catch (exc) {
      parts.alarms.body.prepend(errorBox(exc));
      return;
    }
    await refresh();
  }
  try {
    await refresh();
  } catch (exc) {
    parts.status.replaceChildren(errorBox(exc));
  }
  if (!ctx.alive()) return;
  const stopStream = followSteps(st.network, onStep, (state) => {
    st.stream = state;
    parts.status.dataset.stream = state;
  });
  ctx.onCleanup(stopStream);
  let timer = null;
  const tick = async () => {
    if (!ctx.alive()) return;
    try {
      await refresh();
      st.delay = base;
      parts.status.classList.remove('stale');
    } catch (exc) {
      st.delay = Math.min(st.delay * 2, MAX_POLL_MS); // back off while the service is away
      parts.status.classList.add('stale');
      parts.status.replaceChildren(`Refresh failed (${exc.message}); next try in ${Math.round(st.delay / 1000)} s. The picture below may be old.`);
    }
    if (ctx.alive()) timer = setTimeout(tick, st.delay);
  };
  timer = setTimeout(tick, st.delay);
  ctx.onCleanup(() => clearTimeout(timer));
}
