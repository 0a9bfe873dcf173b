// Now: the operator's situational picture of the network the operations loop runs, refreshed
// by itself (polling with back-off, no reload): a headline ("No overflow expected", or "tank T1
// at 99 % - overflow expected in 25 min"), the schematic with each tank's fill and state, the
// per-tank table (fill, trend, time to overflow expected and at the gamma-quantile, alarms), a
// timeline per tank, the settings in force and the history, the alarms (with Acknowledge for
// operate or write tokens), the ages of the data and the ingestions. Below: the latest plan and
// the form that makes one (js/now/plan.js), which works without live operations too.

import { api } from '../api.js';
import { chartDiv } from '../charts/common.js';
import { h } from '../dom.js';
import { dateTime, parseTime } from '../format.js';
import { errorBox, loading, section } from '../ui.js';
import { headline, seriesPerTank, tankRows } from '../now/model.js';
import { agesPanel, alarmsPanel, historyPanel, settingsPanel, tankTable } from '../now/panels.js';
import { latestOrNull, renderPlanPart } from '../now/plan.js';
import { schematic } from '../now/schematic.js';
import { drawTimeline } from '../now/timeline.js';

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
    timelines: box('now-timelines', 'Observed and planned', `The last ${HOURS_BACK} h of observations, the plan’s expectation with its band ahead, the maximum (dashed) and now.`),
    settings: box('now-settings', 'Settings in force'),
    alarms: box('now-alarms', 'Alarms'),
    history: box('now-history', 'History: steps, applied settings, overrides'),
    ages: box('now-data', 'Data: ages and ingestions'),
  };
  return parts;
}

async function load(ctx, st) {
  const current = await api.operationsCurrent();
  const net = current.network;
  const nowMs = current.now ? parseTime(current.now) : Date.now();
  const since = new Date(nowMs - HOURS_BACK * 3600 * 1000).toISOString();
  const planOf = async (id) => {
    if (!id) return null;
    if (!st.plans.has(id)) st.plans.set(id, await api.plan(id));
    return st.plans.get(id);
  };
  const [network, alarms, latest, obs, history, ingestions, plan, newest] = await Promise.all([
    api.networkNamed(net),
    api.alarms(net, { limit: 200 }),
    api.observationsLatest(net),
    api.observations(net, { since, limit: 500 }),
    api.operationsHistory(net, { limit: 20 }),
    api.ingestions({ limit: 20 }).catch(() => ({ items: [] })),
    planOf(current.plan_id).catch(() => null),
    latestOrNull(net),
  ]);
  return { current, network, alarms: alarms.items, latest, obs: obs.items, history, ingestions, plan, newest };
}

function drawHeadline(el, rows, d) {
  const lines = headline(rows);
  const horizon = d.plan ? ` within the next ${Math.round((d.plan.horizon * d.plan.dt) / 60)} min` : '';
  if (!d.plan) {
    el.replaceChildren(h('div', { class: 'alert alert-info', dataset: { kind: 'no-plan' } }, h('strong', {}, 'No plan in force: '), 'no overflow can be judged ahead.'));
  } else if (!lines.length) {
    el.replaceChildren(h('div', { class: 'alert alert-ok', dataset: { kind: 'ok' } }, h('strong', {}, 'No overflow expected'), horizon));
  } else {
    el.replaceChildren(h('div', { class: 'alert alert-danger', role: 'alert', dataset: { kind: 'overflow' } },
      h('ul', { class: 'headline' }, lines.map((l) => h('li', { dataset: { tank: l.tank } }, l.text)))));
  }
}

async function paint(parts, d, st, ackFn) {
  const series = seriesPerTank(d.network, d.obs);
  const rows = tankRows({ network: d.network, current: d.current, plan: d.plan, alarms: d.alarms, latest: d.latest.items || [], series });
  drawHeadline(parts.headline, rows, d);
  parts.schematic.body.replaceChildren(schematic(d.network, rows, d.plan));
  parts.tanks.body.replaceChildren(tankTable(rows, d.plan ? d.plan.gamma : null));
  parts.settings.body.replaceChildren(...settingsPanel(d.current, d.newest, d.network));
  parts.alarms.body.replaceChildren(...alarmsPanel(d.alarms, ackFn));
  parts.history.body.replaceChildren(historyPanel(d.history));
  parts.ages.body.replaceChildren(...agesPanel(d.current, d.latest, d.ingestions));
  if (st.chartsFor !== d.network.name) {
    st.chartsFor = d.network.name;
    st.charts = Object.fromEntries(d.network.tanks.map((t) => [t.name, chartDiv(`chart-now-${t.name}`, 'chart now-chart')]));
    parts.timelines.body.replaceChildren(h('div', { class: 'grid-timelines' }, Object.values(st.charts)));
  }
  await Promise.all(d.network.tanks.map((t) => drawTimeline(st.charts[t.name], {
    tank: t.name, maxVolume: t.max_volume, points: series[t.name], plan: d.plan, now: d.current.now,
  })));
}

export async function render(root, ctx) {
  root.replaceChildren(h('h1', {}, 'Now'), loading());
  const mePromise = api.me().catch(() => null); // the scope: Acknowledge needs operate or write
  const parts = frame();
  const planPart = h('div', { id: 'plan-part' });
  root.replaceChildren(
    h('h1', {}, 'Now'), parts.status, parts.headline, parts.schematic.section,
    h('div', { class: 'split now-split' }, parts.tanks.section, parts.settings.section),
    parts.alarms.section, parts.timelines.section, parts.history.section, parts.ages.section,
    h('h2', { class: 'plans-title' }, 'Plans'), planPart,
  );
  const st = { plans: new Map(), charts: {}, chartsFor: null, busy: null, delay: Number(ctx.params.get('poll')) || POLL_MS };
  const base = st.delay;
  const refresh = () => {
    if (st.busy) return st.busy;
    st.busy = (async () => {
      const t0 = performance.now();
      const [d, me] = await Promise.all([load(ctx, st), mePromise]);
      const canAck = me && OPERATE.has(me.scope);
      if (!ctx.alive()) return;
      await paint(parts, d, st, canAck ? ack : null);
      const ms = performance.now() - t0;
      parts.status.replaceChildren(`Updated ${dateTime(new Date().toISOString(), { seconds: true })} (wall) · network ${d.network.name} · ${d.current.time ? `step of ${dateTime(d.current.time)}` : 'no control step'} · refreshed every ${Math.round(st.delay / 1000)} s`);
      Object.assign(parts.status.dataset, { stepId: String(d.current.step_id ?? ''), network: d.network.name, renders: String(Number(parts.status.dataset.renders || 0) + 1), ms: ms.toFixed(1) });
    })().finally(() => { st.busy = null; });
    return st.busy;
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
  await renderPlanPart(planPart, ctx, () => render(root, ctx));
  let timer = null;
  const gen = (ctx.nowGen = (ctx.nowGen || 0) + 1); // a new plan renders the page again
  const tick = async () => {
    if (!ctx.alive() || ctx.nowGen !== gen) return;
    try {
      await refresh();
      st.delay = base;
      parts.status.classList.remove('stale');
    } catch (exc) {
      st.delay = Math.min(st.delay * 2, MAX_POLL_MS); // back off while the service is away
      parts.status.classList.add('stale');
      parts.status.replaceChildren(`Refresh failed (${exc.message}); next try in ${Math.round(st.delay / 1000)} s. The picture below may be old.`);
    }
    if (ctx.alive() && ctx.nowGen === gen) timer = setTimeout(tick, st.delay);
  };
  timer = setTimeout(tick, st.delay);
  ctx.onCleanup(() => clearTimeout(timer));
}
