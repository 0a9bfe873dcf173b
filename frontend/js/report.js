// The paper's tables (Svensen et al., Tables 3-10) from a report of GET /compare or
// GET /sweeps/{id}/table: the CSO table (T1..T6, P7..P10, River, Creek, Total, R. %, C. %,
// Tot. %) and the WWTP table (WWTP Vol., Imp. %), one column per scenario, the reference first.
// Volumes are whole m3 and percents have 4 decimals, as in the paper (solver/evaluation/report.py);
// the report is SI and its volumes are shown in the display units of the network in view (units.js).

import { h } from './dom.js';
import { percent, volume } from './format.js';
import { swatch } from './ui.js';
import { unit } from './units.js';

/**
 * report: {scenarios: [{label, error, kpis}], tables: {cso, wwtp}}; colors: one per column.
 */
export function reportTables(report, colors, { percents = true } = {}) {
  const okColumns = report.scenarios.map((s) => s.kpis !== null && s.kpis !== undefined);
  const single = report.tables.cso.columns.length === 1;
  // percents: false (runs of different events or networks) prints the percent rows empty
  const opts = { percents };
  return h(
    'div',
    { class: 'report' },
    h(
      'div',
      { class: 'report-tables' },
      paperTable(report.tables.cso, colors, okColumns, single, 'table-cso', opts),
      paperTable(report.tables.wwtp, colors, okColumns, single, 'table-wwtp', opts),
    ),
    h('p', { class: 'note' }, single
      ? `Volumes in ${unit('volume')}.`
      : !percents
        ? `Volumes in ${unit('volume')}. No percent changes: the runs are not of one event on one network.`
      : `Volumes in ${unit('volume')}. R. %, C. %, Tot. %: change of the river, creek and total overflow against the reference (positive = less overflow). Imp. %: change of the volume sent to the WWTP (positive = more to the WWTP).`),
    report.scenarios.some((s) => s.error)
      ? h('ul', { class: 'notes' }, report.scenarios.filter((s) => s.error).map((s) => h('li', {}, `${s.label}: ${s.error}`)))
      : null,
  );
}

function paperTable(table, colors, okColumns, single, className, { percents = true } = {}) {
  const head = h(
    'tr',
    {},
    h('th', { scope: 'col', class: 'corner' }, table.corner || ''),
    table.columns.map((c, j) =>
      h(
        'th',
        { scope: 'col', class: ['num', j === 0 ? 'reference' : ''], dataset: { column: c } },
        swatch(colors[j]),
        c,
        j === 0 && !single ? h('span', { class: 'ref-note' }, ' (reference)') : null,
      ),
    ),
  );
  const body = table.rows
    .filter((r) => !(single && r.kind === 'percent'))
    .map((r) =>
      h(
        'tr',
        { class: r.kind === 'percent' ? 'percent-row' : 'volume-row', dataset: { row: r.label } },
        h('th', { scope: 'row' }, r.label),
        r.values.map((v, j) => {
          let text;
          if (r.kind === 'percent') text = j === 0 || !percents ? '' : v === null ? 'n/a' : percent(v);
          else text = okColumns[j] ? volume(v) : 'n/a'; // no KPIs: why is in the notes below
          return h('td', { class: 'num', dataset: { column: table.columns[j] } }, text);
        }),
      ),
    );
  return h(
    'table',
    { class: ['paper-table', className], dataset: { table: table.name } },
    h('caption', {}, h('strong', {}, table.title.replace('(m3)', `(${unit('volume')})`))),
    h('thead', {}, head),
    h('tbody', {}, body),
  );
}
