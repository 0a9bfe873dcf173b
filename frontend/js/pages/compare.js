// Compare: runs (or a sweep) side by side. The CSO table in the paper's layout (T1..T6,
// P7..P10, River, Creek, Total, R. %, C. %, Tot. %; one column per scenario, the reference
// first), the WWTP table with its percent row, both exportable as CSV, and the volumes of the
// controlled tanks T2, T3, T4, T6 overlaid, one colour per scenario on every chart and table.

import { api, request } from '../api.js';
import { drawCompareCso } from '../charts/compare_cso.js';
import { drawCompareVolumes } from '../charts/compare_volumes.js';
import { chartDiv, pointsFor } from '../charts/common.js';
import { scenarioColor } from '../colors.js';
import { download, h, select } from '../dom.js';
import { dateTime, describeParams, num, runLabel, volume } from '../format.js';
import { reportTables } from '../report.js';
import { TraceCatalogue } from '../traces.js';
import { displaySystem, shown, unit, useNetwork } from '../units.js';
import { errorBox, loading, section, swatch } from '../ui.js';
import { doneStatus, isDone } from '../vocabulary.js';

export const title = 'Compare';

export async function render(root, ctx) {
  const ids = (ctx.params.get('runs') || '').split(',').map((x) => Number(x.trim())).filter((x) => Number.isInteger(x) && x > 0);
  const sweepId = Number(ctx.params.get('sweep')) || null;
  const results = h('div', { id: 'compare-results' });
  root.replaceChildren(h('h1', {}, 'Compare'), loading());
  const [donePage, sweeps] = await Promise.all([api.runs({ status: doneStatus(), limit: 100 }), api.sweeps({ limit: 50 })]);
  if (!ctx.alive()) return;
  root.replaceChildren(h('h1', {}, 'Compare'), picker(donePage.items, sweeps.items, ids, sweepId), results);
  if (ids.length) await compareRuns(results, ids, ctx);
  else if (sweepId) await compareSweep(results, sweepId, ctx);
  else results.append(section(null, h('p', { class: 'empty' }, 'Choose runs above (the first one is the reference column), or a sweep.')));
}

function picker(runs, sweeps, chosenIds, sweepId) {
  const chosen = chosenIds.slice();
  const order = h('ol', { class: 'chosen', id: 'compare-order' });
  const go = h('button', { type: 'button', class: 'btn primary', id: 'compare-go' }, 'Compare runs');
  const boxes = new Map();
  const drawOrder = () => {
    order.replaceChildren(
      ...chosen.map((id, j) => {
        const r = runs.find((x) => x.id === id);
        return h(
          'li',
          { dataset: { id } },
          swatch(scenarioColor(j)), ' ',
          r ? runLabel(r) : `#${id}`,
          j === 0 ? h('span', { class: 'muted' }, ' (reference)') : h('button', {
            type: 'button',
            class: 'btn small link',
            onclick: () => {
              chosen.splice(j, 1);
              chosen.unshift(id);
              drawOrder();
            },
          }, 'make reference'),
        );
      }),
    );
    if (!chosen.length) order.append(h('li', { class: 'muted' }, 'none chosen'));
    go.disabled = chosen.length === 0;
    for (const [id, box] of boxes) box.checked = chosen.includes(id);
  };
  go.addEventListener('click', () => {
    window.location.hash = `#/compare?runs=${chosen.join(',')}`;
  });
  const list = runs.length
    ? h(
        'table',
        { class: 'data compact', id: 'compare-runs' },
        h('thead', {}, h('tr', {}, ['', 'run', 'event', 'parameters', 'finished (UTC)'].map((c) => h('th', {}, c)))),
        h(
          'tbody',
          {},
          runs.map((r) => {
            const box = h('input', { type: 'checkbox', 'aria-label': `run ${r.id}`, dataset: { id: r.id } });
            boxes.set(r.id, box);
            box.addEventListener('change', () => {
              const at = chosen.indexOf(r.id);
              if (box.checked && at < 0) chosen.push(r.id);
              if (!box.checked && at >= 0) chosen.splice(at, 1);
              drawOrder();
            });
            return h('tr', { dataset: { id: r.id } }, h('td', {}, box), h('td', {}, h('a', { href: `#/runs/${r.id}` }, runLabel(r))), h('td', {}, r.event), h('td', { class: 'small' }, describeParams(r.params)), h('td', {}, dateTime(r.finished_at, { utc: false })));
          }),
        ),
      )
    : h('p', { class: 'empty' }, 'No finished runs yet.');
  const sweepSel = select({ id: 'compare-sweep', 'aria-label': 'sweep' }, [{ value: '', label: 'choose a sweep' }, ...sweeps.map((s) => ({ value: s.id, label: `#${s.id} ${s.name} (${s.status})` }))], sweepId || '');
  const sweepGo = h('button', { type: 'button', class: 'btn', id: 'compare-sweep-go', onclick: () => {
    if (sweepSel.value) window.location.hash = `#/compare?sweep=${sweepSel.value}`;
  } }, 'Show sweep tables');
  drawOrder();
  const details = h(
    'details',
    { class: 'picker', open: chosenIds.length === 0 && !sweepId },
    h('summary', {}, 'Choose runs or a sweep'),
    h('div', { class: 'picker-grid' },
      h('div', {}, h('h3', {}, 'Finished runs'), h('div', { class: 'scroll' }, list)),
      h('div', {}, h('h3', {}, 'Columns, in order'), order, h('div', { class: 'actions' }, go), h('h3', {}, 'Or a sweep'), h('div', { class: 'actions' }, sweepSel, sweepGo))),
  );
  return section(null, details);
}

async function compareRuns(box, ids, ctx) {
  box.replaceChildren(loading('Building the tables…'));
  let report;
  let runs;
  try {
    [report, runs] = await Promise.all([api.compare(ids), Promise.all(ids.map((id) => api.run(id)))]);
  } catch (exc) {
    box.replaceChildren(errorBox(exc));
    return;
  }
  if (!ctx.alive()) return;
  // the display units of the first run's network (units.js)
  useNetwork(await api.networkNamed(runs[0].network).catch(() => null));
  if (!ctx.alive()) return;
  const colors = ids.map((_, j) => scenarioColor(j));
  const csv = h('button', {
    type: 'button',
    class: 'btn',
    id: 'export-csv',
    onclick: async () => download(`ccmpc-compare-${ids.join('-')}.csv`, await api.compare(ids, 'csv')),
  }, 'Export CSV');
  const barDiv = chartDiv('chart-compare-cso');
  const volDiv = chartDiv('chart-compare-volumes');
  const mixed = mixedRuns(runs);
  const floorBox = h('div', { id: 'compare-floor' });
  box.replaceChildren(
    section(
      `Comparison of ${ids.map((i) => `#${i}`).join(', ')}`,
      mixed ? mixedWarning(mixed) : null,
      legend(report.scenarios, colors),
      reportTables(report, colors, { percents: !mixed }),
      h('div', { class: 'actions' }, csv, h('span', { class: 'muted small' }, ` both tables, full precision, as the API’s format=csv${displaySystem() === 'si' ? '' : ' (in SI: m³)'}`)),
    ),
    floorBox,
    section('CSO volume per structure', barDiv),
    section('Volumes of the controlled tanks', volDiv),
  );
  if (!mixed && runs.length) drawFloor(floorBox, report, runs[0], ctx);
  drawCompareCso(barDiv, report.tables.cso, colors);
  if (mixed && mixed.networks.length > 1) {
    volDiv.replaceChildren(h('p', { class: 'empty' }, 'The runs are on different networks: their tanks are not the same, so their volumes are not overlaid.'));
    return;
  }
  await drawVolumes(volDiv, ids.map((id, j) => ({ id, label: report.scenarios[j].label, color: colors[j], ok: !!report.scenarios[j].kpis })), ctx);
}

/** Each run's total CSO against the event's floor (GET /limits): a "to floor" column. */
async function drawFloor(box, report, run, ctx) {
  if (!run.event) return;
  box.replaceChildren(loading('Computing the event’s floor…'));
  let floor;
  try {
    floor = await request('GET', '/limits', { params: { event: run.event, network: run.network } });
  } catch (exc) {
    box.replaceChildren(errorBox(exc));
    return;
  }
  if (!ctx.alive()) return;
  const totals = report.tables.cso.rows.find((r) => r.label === 'Total');
  const rows = report.scenarios.map((s, j) => {
    const total = totals ? totals.values[j] : null;
    const to = total == null ? null : total - floor.floor;
    return h('tr', {},
      h('td', {}, s.label),
      h('td', { class: 'num' }, total == null ? 'n/a' : volume(total)),
      h('td', { class: 'num', dataset: { col: 'to-floor' } }, to == null ? 'n/a' : volume(to)),
      h('td', { class: 'num' }, to == null || !floor.floor ? 'n/a' : `${num(100 * to / floor.floor, 2)} %`));
  });
  box.replaceChildren(section(
    `Distance to the floor of ${floor.event}`,
    h('p', { class: 'muted small' }, `Floor ${volume(floor.floor)} ${unit('volume')}: the all-open run’s ${volume(floor.all_open)} ${unit('volume')} less the ${volume(floor.avoidable)} ${unit('volume')} it spills while the plant takes less than its capacity (${num(shown(floor.capacity_m3s, 'flow'), 4)} ${unit('flow')}). An estimate, not a proof: ${floor.assumptions.join('; ')}.`),
    h('table', { class: 'table', id: 'compare-floor-table' },
      h('thead', {}, h('tr', {}, h('th', {}, 'Run'), h('th', { class: 'num' }, `Total CSO (${unit('volume')})`), h('th', { class: 'num' }, `to floor (${unit('volume')})`), h('th', { class: 'num' }, 'to floor (%)'))),
      h('tbody', {}, rows)),
  ));
}

/** {events, networks} when the runs are not all of one event on one network, else null. */
function mixedRuns(runs) {
  const events = [...new Set(runs.map((r) => r.event || '?'))];
  const networks = [...new Set(runs.map((r) => r.network || '?'))];
  return events.length > 1 || networks.length > 1 ? { events, networks, runs } : null;
}

function mixedWarning(mixed) {
  const what = [];
  if (mixed.events.length > 1) what.push(`rain events (${mixed.events.join(', ')})`);
  if (mixed.networks.length > 1) what.push(`networks (${mixed.networks.join(', ')})`);
  return h(
    'div',
    { class: 'alert alert-warning', role: 'alert', id: 'compare-mixed', dataset: { kind: 'mixed' } },
    h('strong', {}, `These runs are of different ${what.join(' and ')}.`),
    h('p', {}, 'Their volumes are shown side by side, but an improvement of one over another means nothing here, so no percent changes are printed. Compare runs of one event on one network.'),
    h('ul', {}, mixed.runs.map((r) => h('li', {}, `${runLabel(r)}: ${r.event || '?'} on ${r.network || '?'}`))),
  );
}

function legend(scenarios, colors) {
  return h(
    'ul',
    { class: 'legend', id: 'compare-legend' },
    scenarios.map((s, j) => h('li', {}, swatch(colors[j]), h('strong', {}, s.label), j === 0 ? ' (reference) ' : ' ', h('span', { class: 'muted small' }, `${s.params && s.params.event ? `${s.params.event} · ` : ''}${describeParams({ controller: s.controller, ...s.params })}`))),
  );
}

async function drawVolumes(div, scenarios, ctx) {
  // the compared runs' network (the first scenario's), whichever network is chosen
  const first = scenarios.length ? await api.run(scenarios[0].id) : null;
  const network = await api.networkNamed(first ? first.network : '');
  const tanks = network.tanks.filter((t) => t.controlled);
  const cat = new TraceCatalogue(network.traces);
  const names = cat.names('volume', tanks.map((t) => t.name));
  const maxPoints = pointsFor(div, 2);
  const withTraces = await Promise.all(
    scenarios.map(async (sc) => {
      if (!sc.ok) return { ...sc, traces: null };
      try {
        return { ...sc, traces: cat.shown(await api.traces(sc.id, { names, maxPoints })) };
      } catch {
        return { ...sc, traces: null };
      }
    }),
  );
  if (!ctx.alive()) return;
  await drawCompareVolumes(div, withTraces, tanks, cat);
}

const key = (params) => JSON.stringify(Object.keys(params || {}).sort().map((k) => [k, params[k]]));

async function compareSweep(box, sweepId, ctx) {
  box.replaceChildren(loading('Building the tables…'));
  let table;
  let members;
  let sweep;
  try {
    [sweep, table, members] = await Promise.all([api.sweep(sweepId), api.sweepTable(sweepId), api.runs({ sweep_id: sweepId, limit: 500 })]);
  } catch (exc) {
    box.replaceChildren(errorBox(exc));
    return;
  }
  if (!ctx.alive()) return;
  const runs = members.items.slice().sort((a, b) => a.id - b.id);
  // the display units of the sweep's network (units.js)
  useNetwork(await api.networkNamed(runs.length ? runs[0].network : '').catch(() => null));
  if (!ctx.alive()) return;
  const colorOf = new Map(runs.map((r, j) => [key(r.params), scenarioColor(j)]));
  const csv = h('button', {
    type: 'button',
    class: 'btn',
    id: 'export-csv',
    onclick: async () => download(`ccmpc-sweep-${sweepId}.csv`, await api.sweepTable(sweepId, 'csv')),
  }, 'Export CSV');
  const parts = [];
  for (const [name, report] of Object.entries(table.families)) {
    const colors = report.scenarios.map((s) => colorOf.get(key(s.params)) || '#999999');
    const bars = chartDiv(`chart-sweep-cso-${name}`);
    parts.push({ name, report, colors, bars });
  }
  const volDiv = chartDiv('chart-compare-volumes');
  box.replaceChildren(
    section(
      `Sweep #${sweep.id} · ${sweep.name}`,
      h('p', { class: 'muted' }, `${sweep.title} · ${sweep.status}`),
      h('div', { class: 'actions' }, csv),
    ),
    ...parts.map((p) => section(p.report.title || p.name, legend(p.report.scenarios, p.colors), reportTables(p.report, p.colors), p.bars)),
    section('Volumes of the controlled tanks', volDiv),
  );
  for (const p of parts) drawCompareCso(p.bars, p.report.tables.cso, p.colors);
  await drawVolumes(volDiv, runs.map((r, j) => ({ id: r.id, label: runLabel(r), color: scenarioColor(j), ok: isDone(r.status) })), ctx);
}
