// Forecasts: upload an inflow or rain forecast (a file or pasted text) with the server's
// validation problems shown next to the form, at the row, column or field they name; the list
// of stored forecasts with their source; the selected one plotted with its uncertainty band.

import { api, ApiError, canWrite } from '../api.js';
import { drawForecastBands } from '../charts/forecast_bands.js';
import { chartDiv } from '../charts/common.js';
import { field, fill, h, select } from '../dom.js';
import { dateTime, duration, num, parseTime } from '../format.js';
import { shownUnit, useNetwork } from '../units.js';
import { errorBox, kvTable, loading, pager, progressBar, readOnlyNote, section } from '../ui.js';
import { isActive, isDone, statusesWhere, vocabulary } from '../vocabulary.js';

export const title = 'Forecasts';

const PAGE = 20;
const MAX_PROBLEMS = 12;

export async function render(root, ctx) {
  root.replaceChildren(h('h1', {}, 'Forecasts'), loading());
  const [writable, network] = await Promise.all([canWrite(), api.network().catch(() => null)]);
  if (!ctx.alive()) return;
  useNetwork(network); // the plots in its display units (units.js)
  const state = {
    offset: 0,
    kind: '',
    source: '',
    selected: ctx.params.get('id') ? Number(ctx.params.get('id')) : null,
  };
  const listBox = h('div', { id: 'forecast-list' }, loading());
  const plotBox = h('div', { id: 'forecast-plot' });
  root.replaceChildren(
    h('h1', {}, 'Forecasts'),
    writable
      ? uploadCard(ctx, async (fc) => {
          state.offset = 0;
          state.selected = fc.id;
          await refresh();
        })
      : readOnlyNote('Uploading forecasts'),
    section('Stored forecasts', filters(state, () => refresh()), listBox),
    plotBox,
  );

  async function refresh() {
    const page = await api.forecasts({ limit: PAGE, offset: state.offset, kind: state.kind, source: state.source });
    if (!ctx.alive()) return;
    listBox.replaceChildren(forecastTable(page.items, state.selected, (id) => select_(id)), pager(page, (off) => {
      state.offset = off;
      refresh();
    }));
    if (state.selected === null && page.items.length) state.selected = page.items[0].id;
    if (state.selected !== null) await showForecast(state.selected);
  }

  async function select_(id) {
    state.selected = id;
    ctx.setQuery({ id });
    for (const tr of listBox.querySelectorAll('tr[data-id]')) tr.classList.toggle('selected', Number(tr.dataset.id) === id);
    await showForecast(id);
  }

  async function showForecast(id) {
    plotBox.replaceChildren(section(`Forecast #${id}`, loading()));
    try {
      const [fc, data] = await Promise.all([api.forecast(id), api.forecastData(id)]);
      if (!ctx.alive() || state.selected !== id) return;
      const div = chartDiv('chart-forecast');
      const names = Object.keys(data.series);
      const members = data.members ? data.members.length : 1;
      plotBox.replaceChildren(
        section(
          `Forecast #${fc.id}${fc.name ? ` · ${fc.name}` : ''}`,
          h(
            'div',
            { class: 'split-meta' },
            kvTable([
              ['kind', fc.kind],
              ['source', fc.source],
              ['starts', dateTime(fc.reference_time)],
              ['covers', `${num(fc.steps)} steps of ${num(fc.dt)} s (${duration(fc.steps * fc.dt)})`],
              [fc.kind === 'rain' ? 'gauges' : 'inflow points', names.join(', ')],
              ['stored', dateTime(fc.created_at)],
              ...(fc.kind === 'rain' ? [['ensemble members', num(members)]] : []),
              ...(fc.parent_id ? [['made from', `rain forecast #${fc.parent_id}`]] : []),
            ]),
            h('p', { class: 'note' }, `Each panel: the expectation E (line) and the band E ± σ (shaded; clipped at 0), in ${shownUnit(data.unit === 'mm/h' ? 'mm/h' : 'm3/s')}. `, h('a', { href: '#/now' }, 'Plans'), ' use the newest inflow forecast unless told otherwise.'),
          ),
          div,
        ),
      );
      drawForecastBands(div, { x: data.times.map(parseTime), unit: data.unit, series: data.series });
    } catch (exc) {
      if (ctx.alive()) plotBox.replaceChildren(section(`Forecast #${id}`, errorBox(exc)));
    }
  }

  await refresh();
}

function filters(state, onChange) {
  const kind = select({ name: 'kind', 'aria-label': 'kind' }, [{ value: '', label: 'all kinds' }, ...vocabulary().forecast_kinds], state.kind);
  const source = h('input', { type: 'text', name: 'source', placeholder: 'any source (upload, ingest, rain, …)', 'aria-label': 'source', size: 28 });
  kind.addEventListener('change', () => {
    state.kind = kind.value;
    state.offset = 0;
    onChange();
  });
  source.addEventListener('change', () => {
    state.source = source.value.trim();
    state.offset = 0;
    onChange();
  });
  return h('div', { class: 'filters' }, kind, source);
}

function forecastTable(items, selected, onSelect) {
  if (!items.length) return h('p', { class: 'empty' }, 'No forecasts stored yet. Upload one above.');
  return h(
    'table',
    { class: 'data clickable', id: 'forecast-table' },
    h('thead', {}, h('tr', {}, ['id', 'name', 'kind', 'source', 'starts (UTC)', 'steps', 'stored (UTC)', ''].map((c) => h('th', { class: c === 'steps' || c === 'id' ? 'num' : '' }, c)))),
    h(
      'tbody',
      {},
      items.map((f) =>
        h(
          'tr',
          { dataset: { id: f.id }, class: f.id === selected ? 'selected' : '', onclick: () => onSelect(f.id) },
          h('td', { class: 'num' }, `#${f.id}`),
          h('td', {}, f.name || '—'),
          h('td', {}, f.kind),
          h('td', {}, h('span', { class: `badge source source-${['upload', 'ingest', 'rain'].includes(f.source) ? f.source : 'other'}` }, f.source)),
          h('td', {}, dateTime(f.reference_time, { utc: false })),
          h('td', { class: 'num' }, num(f.steps)),
          h('td', {}, dateTime(f.created_at, { utc: false })),
          h('td', {}, h('button', { type: 'button', class: 'btn small', onclick: (e) => { e.stopPropagation(); onSelect(f.id); } }, 'Plot')),
        ),
      ),
    ),
  );
}

// --- upload --------------------------------------------------------------------------------------

function uploadCard(ctx, onStored) {
  const kindInflow = h('input', { type: 'radio', name: 'kind', value: 'inflow', checked: true, id: 'kind-inflow' });
  const kindRain = h('input', { type: 'radio', name: 'kind', value: 'rain', id: 'kind-rain' });
  const modeFile = h('input', { type: 'radio', name: 'mode', value: 'file', checked: true, id: 'mode-file' });
  const modePaste = h('input', { type: 'radio', name: 'mode', value: 'paste', id: 'mode-paste' });
  const fileInput = h('input', { type: 'file', name: 'file', id: 'upload-file', accept: '.csv,.json,text/csv,application/json' });
  const text = h('textarea', { name: 'text', id: 'upload-text', rows: 8, spellcheck: 'false', placeholder: 'time,w1_mean,w1_std,…\n2005-10-19T00:00:00Z,0.01,0.001,…' });
  const name = h('input', { type: 'text', name: 'name', id: 'upload-name', maxlength: 255, placeholder: 'default: the file name' });
  const fileField = field('File', fileInput, { name: 'file', hint: 'CSV (wide: time, <w>_mean, <w>_std, … or long) or JSON; see docs/api.md.' });
  const textField = field('Forecast text', text, { name: 'text' });
  textField.hidden = true;
  const submit = h('button', { type: 'submit', class: 'btn primary', id: 'upload-submit' }, 'Upload');
  const result = h('div', { id: 'upload-result', class: 'form-message', 'aria-live': 'polite' });
  const problems = h('div', { id: 'upload-problems', class: 'problems', hidden: true });
  const form = h(
    'form',
    { class: 'form', id: 'upload-form', novalidate: true },
    h('fieldset', { class: 'inline' }, h('legend', {}, 'Kind'),
      h('label', { for: 'kind-inflow' }, kindInflow, ' inflow (m³/s per inflow point w1…w6)'),
      h('label', { for: 'kind-rain' }, kindRain, ' rain (mm/h per gauge RG1…RG4; its inflow is computed by a run-off job)')),
    h('fieldset', { class: 'inline' }, h('legend', {}, 'From'),
      h('label', { for: 'mode-file' }, modeFile, ' a file'),
      h('label', { for: 'mode-paste' }, modePaste, ' pasted text')),
    fileField,
    textField,
    field('Name', name, { name: 'name' }),
    h('div', { class: 'actions' }, submit),
    result,
  );
  for (const r of [modeFile, modePaste]) {
    r.addEventListener('change', () => {
      fileField.hidden = !modeFile.checked;
      textField.hidden = modeFile.checked;
    });
  }
  form.addEventListener('submit', async (ev) => {
    ev.preventDefault();
    result.replaceChildren();
    problems.hidden = true;
    problems.replaceChildren();
    const kind = kindRain.checked ? 'rain' : 'inflow';
    let blob;
    let filename;
    let content;
    if (modeFile.checked) {
      const file = fileInput.files && fileInput.files[0];
      if (!file) {
        result.append(h('p', { class: 'alert alert-error' }, 'Choose a file first.'));
        return;
      }
      blob = file;
      filename = file.name;
      content = file.size < 5_000_000 ? await file.text() : null;
    } else {
      content = text.value;
      if (!content.trim()) {
        result.append(h('p', { class: 'alert alert-error' }, 'Paste the forecast first.'));
        return;
      }
      const json = content.trim().startsWith('{');
      filename = json ? 'pasted.json' : 'pasted.csv';
      blob = new Blob([content], { type: json ? 'application/json' : 'text/csv' });
    }
    submit.disabled = true;
    submit.textContent = 'Uploading…';
    try {
      const fc = await api.uploadForecast(blob, filename, { kind, name: name.value.trim() || undefined });
      if (!ctx.alive()) return;
      result.append(
        h('p', { class: 'alert alert-ok', dataset: { forecast: fc.id } },
          h('strong', {}, fc.duplicate ? 'Already stored: ' : 'Stored: '),
          `forecast #${fc.id}${fc.name ? ` “${fc.name}”` : ''}, ${num(fc.steps)} steps from ${dateTime(fc.reference_time)}.`),
      );
      if (fc.job_id) watchRunoff(ctx, fc, result, onStored);
      await onStored(fc);
    } catch (exc) {
      if (!ctx.alive()) return;
      if (exc instanceof ApiError && exc.status === 422 && exc.problems.length) {
        showProblems(problems, exc.problems, content, filename);
      } else {
        result.append(errorBox(exc));
      }
    } finally {
      submit.disabled = false;
      submit.textContent = 'Upload';
    }
  });
  return section('Upload a forecast', h('div', { class: 'upload-layout' }, form, problems));
}

function watchRunoff(ctx, fc, box, onStored) {
  const line = h('div', { class: 'runoff' }, h('span', {}, `Run-off job #${fc.job_id} turns the rain into an inflow forecast: `), progressBar({ id: fc.job_id, status: statusesWhere({ waiting: true })[0], progress: 0 }));
  box.append(line);
  ctx.every(1000, async () => {
    const job = await api.job(fc.job_id);
    if (!ctx.alive()) return false;
    line.lastChild.replaceWith(progressBar(job));
    if (isDone(job.status)) {
      const m = /forecasts\/(\d+)/.exec(job.result_url || '');
      if (m) line.append(' ', h('a', { href: `#/forecasts?id=${m[1]}` }, `inflow forecast #${m[1]}`));
      await onStored({ id: m ? Number(m[1]) : fc.id });
      return false;
    }
    return isActive(job.status);
  });
}

/** The problems of a rejected upload, each with the part of the file it names. */
function showProblems(box, problems, content, filename) {
  const lines = content && !/\.json$/i.test(filename || '') && !content.trim().startsWith('{') ? content.split(/\r?\n/) : null;
  const header = lines ? splitCsv(lines[0]) : [];
  box.hidden = false;
  box.setAttribute('role', 'alert');
  const shown = problems.slice(0, MAX_PROBLEMS);
  fill(
    box,
    h('h3', {}, `The server rejected the file: ${num(problems.length)} problem${problems.length === 1 ? '' : 's'}. Nothing was stored.`),
    h(
      'ol',
      { class: 'problem-list' },
      shown.map((p) =>
        h(
          'li',
          { class: 'problem', dataset: { row: p.row ?? '', column: p.column ?? '', field: p.field ?? '' } },
          h('span', { class: 'where' }, where(p)),
          h('span', { class: 'msg' }, p.msg),
          lines && p.row ? snippet(lines, header, p) : null,
        ),
      ),
    ),
    problems.length > shown.length ? h('p', { class: 'muted' }, `… and ${num(problems.length - shown.length)} more.`) : null,
  );
}

function where(p) {
  const parts = [];
  if (p.row !== null && p.row !== undefined) parts.push(`row ${num(p.row)}`);
  if (p.column) parts.push(`column ${p.column}`);
  if (p.field) parts.push(`field ${p.field}`);
  return parts.length ? parts.join(' · ') : 'file';
}

/** The header and the named row of the file, with the named cell marked. */
function snippet(lines, header, p) {
  const row = Number(p.row);
  const col = p.column ? header.indexOf(p.column) : -1;
  const cells = row >= 1 && row <= lines.length ? splitCsv(lines[row - 1]) : [];
  const width = Math.max(header.length, cells.length);
  let cols = Array.from({ length: width }, (_, i) => i);
  if (width > 6) {
    const around = col >= 0 ? col : 1;
    const keep = new Set([0, around - 1, around, around + 1].filter((i) => i >= 0 && i < width));
    cols = [...keep].sort((a, b) => a - b);
  }
  const cell = (tag, text, i) => h(tag, { class: i === col ? 'mark' : '' }, text ?? '');
  const withGaps = (render) => {
    const out = [];
    cols.forEach((i, k) => {
      if (k > 0 && i !== cols[k - 1] + 1) out.push(h('td', { class: 'gap' }, '…'));
      out.push(render(i));
    });
    return out;
  };
  const rows = [h('tr', {}, h('th', { class: 'line' }, '1'), withGaps((i) => cell('th', header[i], i)))];
  if (row > 1) rows.push(h('tr', { class: 'bad' }, h('th', { class: 'line' }, String(row)), withGaps((i) => cell('td', cells[i], i))));
  return h('div', { class: 'snippet-wrap' }, h('table', { class: 'snippet' }, h('tbody', {}, rows)));
}

function splitCsv(line) {
  const out = [];
  let cur = '';
  let quoted = false;
  for (let i = 0; i < (line || '').length; i += 1) {
    const c = line[i];
    if (quoted) {
      if (c === '"' && line[i + 1] === '"') {
        cur += '"';
        i += 1;
      } else if (c === '"') quoted = false;
      else cur += c;
    } else if (c === '"') quoted = true;
    else if (c === ',' || c === ';' || c === '\t') {
      out.push(cur);
      cur = '';
    } else cur += c;
  }
  out.push(cur);
  return out;
}
