// What the Now page derives from the API's answers: each tank's fill now (newest observation,
// else the step's state, marked estimated), its state (normal / high / overflow expected), its
// trend and time to overflow (the API's, GET /operations/current `time_to_overflow`, the
// alarm rule's definition), and the headline.

import { parseTime } from '../format.js';

export const HIGH_PCT = 90; // fill_high's default limit: current.fill_limit_pct wins, an alarm's own over both
export const CSO_M3 = 0.5; // less expected spill than this is solver noise
export const ACTIVE = new Set(['raised']);

/** "25 min", "2 h 05 min", "now": backend/alarms/rules.py minutes(). */
export function minutes(seconds) {
  if (seconds <= 0) return 'now';
  const m = Math.round(seconds / 60);
  if (m < 60) return `${Math.max(m, 1)} min`;
  return `${Math.floor(m / 60)} h ${String(m % 60).padStart(2, '0')} min`;
}

/** Volume (m3) of an observation of tank ``t`` (depth times area), null for other quantities. */
export function obsVolume(o, t) {
  if (o.quantity === 'volume') return o.value;
  if (o.quantity === 'depth') return o.value * t.area;
  return null;
}

/** Newest volume-or-depth observation per tank: {T1: {volume, time}}. */
export function newestPerTank(network, latestItems) {
  const out = {};
  for (const t of network.tanks) {
    for (const o of latestItems) {
      if (o.sensor !== t.name) continue;
      const v = obsVolume(o, t);
      if (v === null) continue;
      const ms = parseTime(o.time);
      if (!out[t.name] || ms > out[t.name].ms) out[t.name] = { volume: v, ms, time: o.time };
    }
  }
  return out;
}

/** Observed volumes of each tank in time order: {T1: [[ms, m3], ...]}. */
export function seriesPerTank(network, items) {
  const out = Object.fromEntries(network.tanks.map((t) => [t.name, []]));
  const byName = Object.fromEntries(network.tanks.map((t) => [t.name, t]));
  const seen = new Set();
  for (const o of items) {
    const t = byName[o.sensor];
    const v = t ? obsVolume(o, t) : null;
    if (v === null || seen.has(`${o.sensor}@${o.time}`)) continue;
    seen.add(`${o.sensor}@${o.time}`);
    out[o.sensor].push([parseTime(o.time), v]);
  }
  for (const s of Object.values(out)) s.sort((a, b) => a[0] - b[0]);
  return out;
}

/** One row per tank: what the schematic and the table show. */
export function tankRows({ network, current, plan, alarms, latest, series }) {
  const newest = newestPerTank(network, latest);
  const ttf = current.time_to_overflow || {};
  const active = alarms.filter((a) => a.state !== 'cleared');
  const configured = current.fill_limit_pct || HIGH_PCT; // [alarms] fill_pct
  return network.tanks.map((t) => {
    const st = (current.state || {})[t.name];
    const obs = newest[t.name];
    const stMs = st && st.time ? parseTime(st.time) : -Infinity;
    let volume = null;
    let source = 'none';
    let time = null;
    if (obs && (!st || st.source !== 'estimated' || obs.ms > stMs)) {
      ({ volume, time } = obs);
      source = 'observed';
    } else if (st) {
      volume = st.volume;
      source = st.source;
      time = st.time;
    }
    const fill = volume === null ? null : (100 * volume) / t.max_volume;
    const mine = active.filter((a) => a.detail && a.detail.tank === t.name);
    const fillAlarm = mine.find((a) => a.rule === 'fill_high');
    const limit = fillAlarm && fillAlarm.detail.threshold_pct ? fillAlarm.detail.threshold_pct : configured;
    const reach = ttf[t.name] || { expected: null, upper: null };
    const spill = plan && plan.expected_cso ? plan.expected_cso[t.name] || 0 : 0;
    const peak = peakPct(plan, t);
    let state = 'normal';
    if (reach.expected !== null || spill > CSO_M3) state = 'overflow';
    else if (fillAlarm || (fill !== null && fill >= limit) || reach.upper !== null || (peak !== null && peak >= limit)) state = 'high';
    return {
      tank: t, volume, fill, source, time, state, reach, spill, alarms: mine, limit, peak,
      trend: trendOf(source === 'observed' ? (series || {})[t.name] : [], plan, t, time),
      flow: flowOf(current, plan, t.orifice),
      setting: (current.settings || {})[t.orifice],
    };
  });
}

/** The highest fill (%) the plan's gamma-quantile volume (else its expectation) reaches over
 *  the horizon, null without a plan. */
function peakPct(plan, t) {
  const v = plan ? ((plan.volume_upper || {})[t.name] || (plan.volumes || {})[t.name]) : null;
  if (!v || !v.length) return null;
  const top = Math.max(...v.filter((x) => x !== null));
  return Number.isFinite(top) ? (100 * top) / t.max_volume : null;
}

/** m3/s through ``outlet`` now: the plan's flow, unless an override holds the outlet (then 0
 *  when it is closed, else unknown: the plan's flow is for another opening). */
export function flowOf(current, plan, outlet) {
  const held = (current.overrides || []).find((o) => o.active && o.outlet === outlet);
  if (held) return held.setting === 0 ? 0 : null;
  return plan && plan.planned_flow && plan.planned_flow[outlet] !== undefined ? plan.planned_flow[outlet] : null;
}

/** m3/h from the last two observations when the newest of them is the volume shown (``time``),
 *  else from the plan's first step, with where it came from: readings older than an estimate
 *  say nothing of where the tank goes now. */
export function trendOf(points, plan, t, time) {
  if (points && points.length >= 2) {
    const [a, b] = points.slice(-2);
    const shown = time ? parseTime(time) : b[0];
    if (b[0] > a[0] && b[0] >= shown) return { rate: ((b[1] - a[1]) * 3600000) / (b[0] - a[0]), from: 'observed' };
  }
  const v = plan && plan.volumes ? plan.volumes[t.name] : null;
  if (v && v.length >= 2 && v[0] !== null && v[1] !== null) {
    return { rate: ((v[1] - v[0]) * 3600) / plan.dt, from: 'planned' };
  }
  return null;
}

/** The headline: {level, lines}. level "ok" (green) only when no tank is at or above its fill
 *  limit now and none is near its maximum within the horizon (the plan's time to overflow,
 *  expected or at the gamma-quantile, its spill, its peak at or above the fill limit); else
 *  "danger" (an overflow expected) or "warning", with one sentence per tank at risk, the worst
 *  first ("tank T1 at 99 % - overflow expected in 25 min"). */
export function headline(rows, horizonS) {
  const within = horizonS ? ` within the next ${minutes(horizonS)}` : ' within the horizon';
  const out = [];
  for (const r of rows) {
    const pct = r.fill === null ? '?' : Math.round(r.fill);
    const head = `tank ${r.tank.name} at ${pct} %`;
    let what = null;
    let level = 'warning';
    let key = 3e9;
    if (r.reach.expected !== null) {
      what = r.reach.expected <= 0 ? 'overflow now' : `overflow expected in ${minutes(r.reach.expected)}`;
      level = 'danger';
      key = r.reach.expected;
    } else if (r.spill > CSO_M3) {
      what = `overflow expected${within}`;
      level = 'danger';
      key = 1e9;
    } else if (r.reach.upper !== null) {
      what = `overflow possible in ${minutes(r.reach.upper)} (at the γ-quantile)`;
      key = 1.5e9 + r.reach.upper;
    } else if (r.fill !== null && r.fill >= r.limit) {
      what = `at or above the ${num0(r.limit)} % fill limit`;
      key = 2e9 - r.fill;
    } else if (r.peak !== null && r.peak >= r.limit) {
      what = `near its maximum: up to ${Math.round(r.peak)} %${within} (at the γ-quantile)`;
      key = 2.5e9 - r.peak;
    }
    if (what) out.push({ tank: r.tank.name, level, key, text: `${head} - ${what}` });
  }
  out.sort((a, b) => a.key - b.key);
  const level = out.some((l) => l.level === 'danger') ? 'danger' : out.length ? 'warning' : 'ok';
  return { level, lines: out };
}

const num0 = (x) => String(Math.round(x));
