// The Now page's panels: the tank table, the settings in force (and the newest plan's when they
// differ), the history of steps, applied settings and overrides, the alarms with an Acknowledge
// button, and the ages of the data with the ingestion outcomes.

import { h } from '../dom.js';
import { dateTime, duration, num, parseTime, UNIT, volume, volumeRate } from '../format.js';
import { shownText } from '../units.js';
import { minutes } from './model.js';

const STATE = { normal: 'normal', high: 'high', overflow: 'overflow expected' };

function ttfCell(s, cls) {
  return h('td', { class: `num ${cls}` }, s === null || s === undefined ? '—' : minutes(s));
}

export function tankTable(rows, gamma) {
  const q = gamma ? ` (γ = ${gamma})` : '';
  return h('div', { class: 'table-box' }, h('table', { class: 'data', id: 'now-tanks' },
    h('thead', {}, h('tr', {}, ['tank', 'fill', `volume (${UNIT.volume})`, 'source', `trend (${UNIT.volume}/h)`, 'time to overflow, expected', `at the quantile${q}`, 'state', 'alarms'].map((c, i) => h('th', { class: i > 0 && i < 7 && i !== 3 ? 'num' : '' }, c)))),
    h('tbody', {}, rows.map((r) => h('tr', { dataset: { tank: r.tank.name, state: r.state } },
      h('th', { scope: 'row' }, r.tank.name),
      h('td', { class: 'num fill' }, r.fill === null ? '—' : `${num(r.fill, 0)} %`),
      h('td', { class: 'num' }, r.volume === null ? '—' : `${volume(r.volume)} / ${volume(r.tank.max_volume)}`),
      h('td', { class: `source src-${r.source}` }, r.source === 'estimated' ? 'estimated' : r.source === 'observed' ? 'observed' : 'no data'),
      h('td', { class: 'num trend' }, r.trend ? `${r.trend.rate > 0.5 ? '↑' : r.trend.rate < -0.5 ? '↓' : '→'} ${volumeRate(r.trend.rate)}${r.trend.from === 'planned' ? ' (plan)' : ''}` : '—'),
      ttfCell(r.reach.expected, 'ttf-expected'),
      ttfCell(r.reach.upper, 'ttf-upper'),
      h('td', {}, h('span', { class: `pill state-${r.state}` }, STATE[r.state])),
      h('td', { class: 'alarm-state' }, r.alarms.length ? r.alarms.map((a) => `${a.rule} (${a.state})`).join(', ') : '—'),
    ))),
  ));
}

function settingsTable(id, settings, network) {
  return h('table', { class: 'data compact', id },
    h('thead', {}, h('tr', {}, h('th', {}, 'outlet'), h('th', {}, 'tank'), h('th', { class: 'num' }, 'setting'))),
    h('tbody', {}, Object.entries(settings || {}).map(([o, v]) => {
      const t = network.tanks.find((x) => x.orifice === o);
      return h('tr', { dataset: { outlet: o } }, h('th', { scope: 'row' }, o), h('td', {}, t ? t.name : ''), h('td', { class: 'num' }, `${num(v * 100, 1)} %`));
    })));
}

export function settingsPanel(current, latestPlan, network) {
  const parts = [];
  if (current.time === null) {
    parts.push(h('p', { class: 'alert alert-info', id: 'ops-none' }, `No control step yet: the operations loop is not running (operations disabled) or has not planned. The safe rule (${current.safe_rule ? current.safe_rule.title : 'of the network'}) is shown.`));
  }
  parts.push(h('p', { id: 'ops-in-force' },
    h('strong', {}, `In force (${current.source}${current.expired ? ', expired' : ''})`),
    current.time ? ` since ${dateTime(current.time)} until ` : '',
    current.valid_until ? h('strong', { id: 'ops-valid-until' }, dateTime(current.valid_until)) : '',
    current.plan_id ? ` · plan #${current.plan_id}` : '',
    current.source === 'fallback' && current.safe_rule ? h('span', { id: 'ops-safe-rule' }, ` · safe rule: ${current.safe_rule.title}`) : ''));
  parts.push(settingsTable('ops-settings', current.settings, network));
  if ((current.overrides || []).length) {
    parts.push(h('p', { class: 'note' }, 'Overrides in force: ', current.overrides.map((o) => `${o.outlet} at ${num(o.setting * 100, 0)} % until ${dateTime(o.until)} (${o.by}: ${o.reason})`).join('; ')));
  }
  if (latestPlan && latestPlan.id !== current.plan_id) {
    const differs = Object.entries(latestPlan.settings).some(([o, v]) => Math.abs(v - (current.settings[o] ?? NaN)) > 1e-6 || !(o in current.settings));
    if (differs) {
      parts.push(h('p', { class: 'note', id: 'newest-plan-note' }, `The newest plan (#${latestPlan.id}, ${dateTime(latestPlan.created_at)}) recommends other settings:`));
      parts.push(settingsTable('newest-plan-settings', latestPlan.settings, network));
    }
  }
  if ((current.warnings || []).length) {
    parts.push(h('ul', { class: 'warnings', id: 'ops-warnings' }, current.warnings.map((w) => h('li', {}, w))));
  }
  return parts;
}

const fmtSettings = (s) => Object.entries(s || {}).map(([o, v]) => `${o} ${num(v * 100, 0)} %`).join(', ');

export function historyPanel(history) {
  const steps = (history.steps && history.steps.items) || [];
  const applied = (history.applied && history.applied.items) || [];
  const overrides = (history.overrides && history.overrides.items) || [];
  const rows = [
    ...steps.map((s) => ({ t: s.time, kind: `step (${s.source})`, what: fmtSettings(s.settings), who: 'the loop', why: s.plan_id ? `plan #${s.plan_id}${s.warnings.length ? `; ${s.warnings[0]}` : ''}` : (s.inputs && s.inputs.fallback_reason ? `${s.inputs.safe_rule ? `safe rule (${s.inputs.safe_rule}): ` : ''}${s.inputs.fallback_reason}` : (s.warnings[0] || '')) })),
    ...applied.map((a) => ({ t: a.time, kind: 'applied', what: fmtSettings(a.settings), who: a.by, why: a.note || '' })),
    ...overrides.map((o) => ({ t: o.start, kind: o.cancelled_at ? 'override (cancelled)' : o.active ? 'override (active)' : 'override', what: `${o.outlet} ${num(o.setting * 100, 0)} % until ${dateTime(o.until)}`, who: o.by, why: o.reason })),
  ].sort((a, b) => parseTime(b.t) - parseTime(a.t)).slice(0, 40);
  if (!rows.length) return h('p', { class: 'empty' }, 'No steps, applied settings or overrides yet.');
  return h('div', { class: 'table-box scroll' }, h('table', { class: 'data compact', id: 'ops-history' },
    h('thead', {}, h('tr', {}, ['time', 'what', 'settings', 'who', 'why'].map((c) => h('th', {}, c)))),
    h('tbody', {}, rows.map((r) => h('tr', { dataset: { kind: r.kind.split(' ')[0] } }, h('td', {}, dateTime(r.t)), h('td', {}, r.kind), h('td', {}, r.what), h('td', {}, r.who), h('td', {}, r.why))))));
}

/** An alarm an escalation re-opened: " · re-opened 06:10 (acknowledged before by X)"; else "". */
function reopened(a) {
  const past = a.detail && Array.isArray(a.detail.history) ? a.detail.history : [];
  const last = [...past].reverse().find((e) => e.reopened);
  if (!last || a.acknowledged_by) return '';
  const ack = [...past].reverse().find((e) => e.change === 'acknowledged');
  return ` · re-opened ${dateTime(last.at)}${ack ? ` (acknowledged before by ${ack.by})` : ''}`;
}

/** Alarms by state, each group in the API's order (the active ones worst first, then by onset;
 *  the cleared newest first); ``onAck(alarm)`` given (operate or write scope): an Acknowledge
 *  button. */
export function alarmsPanel(alarms, onAck) {
  const group = (id, title, list, withButton) => h('div', { class: 'alarm-group', id },
    h('h3', {}, `${title} (${list.length})`),
    list.length ? h('ul', { class: 'alarm-list' }, list.map((a) => h('li', { class: `alarm sev-${a.severity}`, dataset: { alarmId: String(a.id), key: a.key, state: a.state } },
      h('span', { class: 'pill' }, a.severity), ' ', h('strong', {}, shownText(a.message)),
      h('span', { class: 'muted' }, ` · raised ${dateTime(a.raised_at)}${a.acknowledged_by ? ` · acknowledged by ${a.acknowledged_by}` : ''}${reopened(a)}${a.cleared_at ? ` · cleared ${dateTime(a.cleared_at)}` : ''}`),
      a.step_id ? h('span', { class: 'muted' }, ` · step #${a.step_id}`) : '',
      withButton && onAck ? h('button', { type: 'button', class: 'btn small ack', onclick: (ev) => { ev.target.disabled = true; onAck(a); } }, 'Acknowledge') : null,
    ))) : h('p', { class: 'empty' }, 'none'));
  return [
    group('alarms-active', 'Active', alarms.filter((a) => a.state === 'raised'), true),
    group('alarms-acknowledged', 'Acknowledged', alarms.filter((a) => a.state === 'acknowledged'), false),
    group('alarms-cleared', 'Cleared', alarms.filter((a) => a.state === 'cleared').slice(0, 10), false),
  ];
}

export function agesPanel(current, latest, ingestions) {
  const nowMs = current.now ? parseTime(current.now) : Date.now();
  const items = latest.items || [];
  const newestObs = items.reduce((m, o) => Math.max(m, parseTime(o.time)), -Infinity);
  const inp = current.inputs || {};
  const fcAge = inp.forecast_issued ? (nowMs - parseTime(inp.forecast_issued)) / 1000 : null;
  const rows = [
    ['service clock', current.now ? dateTime(current.now) : 'not set'],
    ['newest observation', Number.isFinite(newestObs) ? `${dateTime(new Date(newestObs).toISOString())} (${duration(Math.max(0, (nowMs - newestObs) / 1000))} old)` : 'none'],
    ['newest forecast used', inp.forecast_issued ? `#${inp.forecast_id} issued ${dateTime(inp.forecast_issued)} (${duration(Math.max(0, fcAge))} old)` : 'none'],
  ];
  const ing = (ingestions && ingestions.items) || [];
  // the gateways the service watches ([alarms] gateways): last contact in wall time
  const gateways = (current.gateways || []).map((g) => h('tr', { dataset: { gateway: g.name, silent: String(g.silent) } },
    h('th', { scope: 'row' }, `gateway ${g.name}`),
    h('td', {}, g.last_contact ? `last contact ${dateTime(g.last_contact)} (${duration(Math.max(0, g.age_s))} ago)${g.silent ? ': silent' : ''}` : 'never heard from')));
  return [
    h('table', { class: 'kv', id: 'now-ages' }, h('tbody', {}, [...rows.map(([k, v]) => h('tr', {}, h('th', { scope: 'row' }, k), h('td', {}, v))), ...gateways])),
    h('h3', {}, 'Ingestions'),
    ing.length ? h('div', { class: 'table-box scroll' }, h('table', { class: 'data compact', id: 'now-ingestions' },
      h('thead', {}, h('tr', {}, ['when', 'source', 'status', 'detail', 'result'].map((c) => h('th', {}, c)))),
      h('tbody', {}, ing.slice(0, 20).map((i) => h('tr', { dataset: { status: i.status } }, h('td', {}, dateTime(i.created_at)), h('td', {}, i.source), h('td', {}, h('span', { class: `pill ing-${i.status}` }, i.status)), h('td', {}, i.detail), h('td', {}, i.forecast_id ? `forecast #${i.forecast_id}` : i.plan_id ? `plan #${i.plan_id}` : '')))))) : h('p', { class: 'empty', id: 'now-ingestions' }, 'No ingestion has run (no [[ingest]] source, or none yet).'),
  ];
}

const pct = (x) => (x === null || x === undefined ? '—' : `${num(x * 100, 0)} %`);
const fixed = (x, d) => (x === null || x === undefined ? '—' : num(x, d));

/** The forecast's error the loop learned ([operations] uncertainty = "learned"), per inflow by
 *  lead time: multiplicative bias a, additive bias b (m³/s), relative spread r, the evidence
 *  (pairs of the lead, wet pairs) and the coverage of the γ-quantile steered by; or, with the
 *  paper's uncertainty, a line saying so. */
export function learningPanel(current) {
  const l = current.learning;
  if (current.uncertainty !== 'learned' || !l) {
    return [h('p', { class: 'note', id: 'now-learning-none' }, current.time === null ? 'No control step yet.' : 'The paper’s uncertainty: the forecast is steered by as given (sigma = p · actual / 3). [operations] uncertainty = "learned" learns its bias and spread from the inflows that came.')];
  }
  const leads = l.lead_minutes || [];
  const head = h('tr', {}, h('th', {}, 'inflow'), h('th', {}, 'in use'), h('th', {}, 'quantity'), ...leads.map((m) => h('th', { class: 'num' }, `${num(m, 0)} min`)));
  const body = [];
  for (const [name, f] of Object.entries(l.inflows || {})) {
    const use = f.used ? (f.spread_used ? 'bias and spread' : 'bias') : `not yet (${num(f.pooled_pairs || 0, 0)} of ${num(l.min_pairs, 0)} pairs)`;
    const lines = [
      ['a (forecast = a · realized + b)', f.scale, (x) => fixed(x, 2)],
      ['b (m³/s)', f.offset_m3s, (x) => fixed(x, 3)],
      ['spread r (sigma = r · mean)', f.spread, (x) => fixed(x, 2)],
      ['pairs / wet pairs', (f.pairs || []).map((p, i) => [p, (f.wet_pairs || [])[i]]), ([p, w]) => `${num(p || 0, 0)} / ${num(w || 0, 0)}`],
      [`coverage of the γ-quantile`, f.coverage, pct],
    ];
    lines.forEach(([label, values, fmt], i) => body.push(h('tr', { dataset: { inflow: name, quantity: String(i) } },
      i === 0 ? h('th', { scope: 'row', rowSpan: lines.length }, name) : null,
      i === 0 ? h('td', { rowSpan: lines.length, class: f.used ? 'learn-used' : 'learn-waiting' }, use) : null,
      h('td', {}, label), ...(values || []).map((v) => h('td', { class: 'num' }, fmt(v))))));
  }
  const r = l.realized;
  const realized = r ? h('p', { class: 'note', id: 'now-learning-realized' }, `Realized inflows of ${dateTime(r.row_time)} (mass balance of the levels, ± its error): `,
    Object.entries(r.flows_m3s).map(([n, v]) => `${n} ${v === null ? '—' : num(v, 3)} ± ${fixed(r.std_m3s[n], 3)} m³/s`).join(', ')) : null;
  const memory = l.memory === 'window' ? `a window of ${l.window} steps` : `a forgetting factor of ${l.forgetting}`;
  return [
    h('p', { class: 'note' }, `Learned from the inflows reconstructed from the levels, with ${memory}; used once an inflow has ${num(l.min_pairs, 0)} pairs. An alarm (forecast_bias) tells when a bias leaves its band.`),
    h('div', { class: 'table-box scroll' }, h('table', { class: 'data compact', id: 'now-learning' }, h('thead', {}, head), h('tbody', {}, body))),
    realized,
  ].filter(Boolean);
}
