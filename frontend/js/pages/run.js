// Run detail: the traces of one closed-loop run in a time window (tank volumes against their
// maxima, orifice settings, planned against realized outflows, CSO flows, forecast against actual
// inflow) and its KPIs. Choosing a window, or zooming a chart, asks the server for that window
// again at about one point per pixel (its min-max downsampling keeps the peaks), so a 13-day run
// stays light.

import { api, ApiError } from '../api.js';
import { drawCsoFlows } from '../charts/cso_flows.js';
import { drawInflows } from '../charts/inflows.js';
import { drawOrificeSettings } from '../charts/orifice_settings.js';
import { drawOutflows } from '../charts/outflows.js';
import { drawTankVolumes } from '../charts/tank_volumes.js';
import { chartDiv, pointsFor } from '../charts/common.js';
import { h } from '../dom.js';
import { controllerLabel, dateTime, describeParams, duration, num, parseTime, runLabel, volume } from '../format.js';
import { TraceCatalogue } from '../traces.js';
import { alertBox, errorBox, kvTable, loading, progressBar, section, statusBadge } from '../ui.js';
import { shownUnit, useNetwork } from '../units.js';
import { isActive, isDone } from '../vocabulary.js';

export const title = 'Run';

const DAY = 86400;
// made on first use: building it when the module loads cost every page's first render (Now's
// too: app.js imports every page) 9-39 ms at a load average of 9
let dayFormat = null;
const dayLabel = {
  format(date) {
    dayFormat ||= new Intl.DateTimeFormat('en-GB', { day: 'numeric', month: 'short', timeZone: 'UTC' });
    return dayFormat.format(date);
  },
};

export async function render(root, ctx) {
  const id = Number(ctx.match[1]);
  root.replaceChildren(h('h1', {}, `Run #${id}`), loading());
  let run;
  try {
    run = await api.run(id);
  } catch (exc) {
    if (!(exc instanceof ApiError) || exc.status !== 404) throw exc;
    if (ctx.alive()) root.replaceChildren(missingRun(id));
    return;
  }
  // the run's own network (its tanks, outlets and events), whichever network is chosen
  const [network, events] = await Promise.all([api.networkNamed(run.network), api.events(run.network)]);
  if (!ctx.alive()) return;
  useNetwork(network); // its display units (units.js): volumes and flows in ft3 and cfs for "us"
  const event = events.find((e) => e.name === run.event);
  root.replaceChildren(header(run));
  if (!isDone(run.status)) {
    const box = h('div', { id: 'run-progress' }, progressBar(run));
    root.append(section('Progress', box, run.error ? h('pre', { class: 'error-text' }, run.error) : null));
    if (isActive(run.status)) {
      ctx.every(1000, async () => {
        const job = await api.job(id);
        if (!ctx.alive()) return false;
        box.replaceChildren(progressBar(job));
        if (isDone(job.status)) {
          await render(root, ctx);
          return false;
        }
        return isActive(job.status);
      });
    }
    return;
  }
  const total = run.sim_time || (event ? event.duration_s : 0);
  const startMs = event ? parseTime(event.start) : 0;
  // the run's trace families as the API lists them: names and units, never built here
  const cat = new TraceCatalogue(run.traces);
  const tanks = network.tanks.map((t) => t.name);
  const orifices = network.tanks.filter((t) => t.controlled).map((t) => t.orifice);
  const labels = network.structures.map((s) => s.label);
  const charts = [
    {
      title: `Tank volumes ${tanks.length > 1 ? `${tanks[0]}…${tanks[tanks.length - 1]}` : tanks.join('')} and their maxima`,
      id: 'chart-volumes',
      cols: 3,
      names: cat.names('volume', tanks),
      draw: (div, tr) => drawTankVolumes(div, tr, network.tanks, startMs, cat),
    },
    {
      title: 'Orifice settings',
      id: 'chart-settings',
      cols: 1,
      names: cat.names('setting', orifices),
      draw: (div, tr) => drawOrificeSettings(div, tr, orifices, startMs, cat),
    },
    {
      title: 'Planned and realized outflows',
      id: 'chart-outflows',
      cols: 2,
      names: orifices.flatMap((o) => cat.names('planned', [o]).concat(cat.names('realized', [o]))),
      draw: (div, tr) => drawOutflows(div, tr, orifices, startMs, cat),
    },
    {
      title: 'CSO flow per structure',
      id: 'chart-cso',
      cols: 2,
      names: cat.names('cso', labels),
      draw: (div, tr) => drawCsoFlows(div, tr, network.structures, startMs, cat),
    },
    {
      title: 'Inflow forecast and actual inflow',
      id: 'chart-inflows',
      cols: 3,
      names: network.inflows.flatMap((w) => ['w_mean', 'w_std', 'w_actual'].flatMap((k) => cat.names(k, [w]))),
      draw: (div, tr) => drawInflows(div, tr, network.inflows, startMs, cat),
    },
  ];
  for (const c of charts) {
    c.div = chartDiv(c.id);
    c.status = h('p', { class: 'chart-status muted small' });
  }

  const win = {
    start: clamp(Number(ctx.params.get('start') ?? 0), 0, total),
    end: clamp(Number(ctx.params.get('end') ?? total), 0, total),
  };
  if (!(win.end > win.start)) Object.assign(win, { start: 0, end: total });
  const windowBox = windowSelector(total, startMs, win, (s, e) => setWindow(s, e));
  root.append(section('Time window', windowBox.node));
  for (const c of charts) {
    root.append(section(c.title, c.status, c.names.length ? c.div : h('p', { class: 'empty' }, 'This run has no such traces.')));
  }
  const kpiScope = h('p', { class: 'note kpi-scope', id: 'kpi-scope' });
  root.append(kpiSection(run, network, kpiScope));

  let controller = null;
  let suppress = false;

  function setWindow(start, end) {
    win.start = clamp(start, 0, total);
    win.end = clamp(end, 0, total);
    if (!(win.end > win.start)) {
      win.start = 0;
      win.end = total;
    }
    windowBox.update(win);
    showKpiScope(kpiScope, win, total, startMs);
    ctx.setQuery(win.start === 0 && win.end === total ? {} : { start: Math.round(win.start), end: Math.round(win.end) });
    return load();
  }

  async function load() {
    if (controller) controller.abort();
    controller = new AbortController();
    const { signal } = controller;
    windowBox.busy(true);
    await Promise.all(
      charts.filter((c) => c.names.length).map(async (c) => {
        const maxPoints = pointsFor(c.div, c.cols);
        try {
          const traces = await api.traces(id, { names: c.names, start: win.start, end: win.end, maxPoints, signal });
          if (!ctx.alive() || signal.aborted) return;
          suppress = true;
          await c.draw(c.div, cat.shown(traces));
          suppress = false;
          const n = Math.max(...Object.values(traces.series).map((s) => s.t.length));
          const steps = Math.min(traces.steps, Math.floor((win.end - win.start) / traces.dt) + 1);
          c.status.textContent = `${num(n)} points per series${traces.downsampled ? ` (of ${num(steps)} steps in the window, min-max downsampled on the server: peaks kept)` : ' (every step)'}`;
          c.div.dataset.points = String(n);
          c.div.dataset.window = `${win.start},${win.end}`;
          if (c.id === 'chart-cso' && noCso(traces)) {
            c.status.append(h('strong', { class: 'no-cso', id: 'no-cso-window' }, ' No CSO at any structure in this window.'));
          }
          if (!c.listening && c.div.on) {
            c.listening = true;
            c.div.on('plotly_relayout', (ev) => onZoom(ev));
          }
        } catch (exc) {
          if (exc.name === 'AbortError' || !ctx.alive()) return;
          c.div.replaceChildren(errorBox(exc, { onRetry: load }));
        }
      }),
    );
    if (!signal.aborted) windowBox.busy(false);
  }

  let zoomTimer = null;
  function onZoom(ev) {
    if (suppress) return;
    const keys = Object.keys(ev || {});
    if (keys.some((k) => /^xaxis\d*\.autorange$/.test(k))) {
      clearTimeout(zoomTimer);
      zoomTimer = setTimeout(() => setWindow(0, total), 150);
      return;
    }
    const k0 = keys.find((k) => /^xaxis\d*\.range\[0\]$/.test(k));
    const k1 = keys.find((k) => /^xaxis\d*\.range\[1\]$/.test(k));
    let range = null;
    if (k0 && k1) range = [ev[k0], ev[k1]];
    else {
      const kr = keys.find((k) => /^xaxis\d*\.range$/.test(k));
      if (kr) range = ev[kr];
    }
    if (!range) return;
    const toS = (v) => (parseTime(typeof v === 'string' ? v.replace(' ', 'T') : v) - startMs) / 1000;
    const [s, e] = range.map(toS);
    if (!Number.isFinite(s) || !Number.isFinite(e)) return;
    clearTimeout(zoomTimer);
    zoomTimer = setTimeout(() => setWindow(s, e), 250);
  }
  showKpiScope(kpiScope, win, total, startMs);
  ctx.onCleanup(() => {
    clearTimeout(zoomTimer);
    if (controller) controller.abort();
  });

  await load();
}

/** A run that does not exist: say so, with the ways back. */
function missingRun(id) {
  return h(
    'section',
    { class: 'card missing', id: 'missing-run', dataset: { run: id } },
    h('h1', {}, `Run #${id} not found`),
    h('p', {}, `There is no run #${id} on this server (it may have been deleted, or the link is from another server).`),
    h('p', { class: 'actions' }, h('a', { class: 'btn primary', href: '#/runs', id: 'back-to-runs' }, '← Back to the runs'), ' ', h('a', { class: 'btn', href: '#/now' }, 'Go to Now')),
  );
}

const noCso = (traces) => Object.values(traces.series).every((sr) => sr.values.every((v) => !Number.isFinite(v) || Math.abs(v) <= 1e-9));

/** Say whether the KPIs are the whole run's or not the window's (they are always the run's). */
function showKpiScope(node, win, total, startMs) {
  const whole = win.start <= 0 && win.end >= total;
  node.dataset.scope = whole ? 'run' : 'run-not-window';
  node.textContent = whole
    ? `These KPIs are for the whole run (${dateTime(startMs)} → ${dateTime(startMs + total * 1000)}), the same span the charts show.`
    : `These KPIs are for the whole run (${dateTime(startMs)} → ${dateTime(startMs + total * 1000)}), not only the window the charts show (${dateTime(startMs + win.start * 1000)} → ${dateTime(startMs + win.end * 1000)}).`;
}

function clamp(v, lo, hi) {
  return Number.isFinite(v) ? Math.min(hi, Math.max(lo, v)) : lo;
}

function header(run) {
  return h(
    'div',
    { class: 'page-head' },
    h('h1', {}, `Run #${run.id} · ${runLabel(run)}`),
    h(
      'p',
      { class: 'plan-meta' },
      statusBadge(run.status), ' ',
      `${controllerLabel(run.controller)} on ${run.event || '?'} · ${describeParams(run.params)}`,
      run.forecast_id ? [' · steered by ', h('a', { href: `#/forecasts?id=${run.forecast_id}` }, `forecast #${run.forecast_id}`)] : ' · synthetic forecast',
      run.sweep_id ? [' · part of ', h('a', { href: `#/compare?sweep=${run.sweep_id}` }, `sweep #${run.sweep_id}`)] : null,
      ` · created ${dateTime(run.created_at)}`,
      ' · ', h('a', { href: `#/compare?runs=${run.id}` }, 'paper tables'),
    ),
    run.warnings && run.warnings.length ? alertBox('warning', 'Warnings:', run.warnings.join('; ')) : null,
  );
}

function windowSelector(total, startMs, win, onApply) {
  const days = total / DAY;
  const from = h('input', { type: 'number', id: 'window-from', min: 0, max: days.toFixed(3), step: 'any', value: (win.start / DAY).toFixed(2) });
  const to = h('input', { type: 'number', id: 'window-to', min: 0, max: days.toFixed(3), step: 'any', value: (win.end / DAY).toFixed(2) });
  const summary = h('p', { class: 'muted', id: 'window-summary' });
  const apply = h('button', { type: 'submit', class: 'btn primary', id: 'window-apply' }, 'Show window');
  const whole = h('button', { type: 'button', class: 'btn', id: 'window-whole', onclick: () => onApply(0, total) }, 'Whole run');
  const chips = [];
  for (let d = 0; d < Math.ceil(days - 1e-9); d += 1) {
    chips.push(h('button', {
      type: 'button',
      class: 'chip',
      dataset: { day: d },
      title: `day ${d + 1} of the run (${d} to ${d + 1} days after the start)`,
      onclick: () => onApply(d * DAY, Math.min(total, (d + 1) * DAY)),
    }, `day ${d + 1} · ${dayLabel.format(new Date(startMs + d * DAY * 1000))}`));
  }
  const form = h(
    'form',
    { class: 'window-form', id: 'window-form' },
    h('label', { for: 'window-from' }, 'From'), from,
    h('label', { for: 'window-to' }, 'to'), to,
    h('span', { class: 'muted', id: 'window-days-note' }, ` days after the start (0 = ${dateTime(startMs)}; day 1 of the run is 0 to 1)`),
    apply, whole,
  );
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    onApply(Number(from.value) * DAY, Number(to.value) * DAY);
  });
  const node = h('div', {}, form, h('div', { class: 'chips', 'aria-label': 'one day' }, chips), summary,
    h('p', { class: 'hint' }, 'Zoom a chart (drag across it) to fetch that window at full detail; double-click to go back to the whole run.'));
  const update = (w) => {
    from.value = (w.start / DAY).toFixed(2);
    to.value = (w.end / DAY).toFixed(2);
    summary.textContent = `Showing ${dateTime(startMs + w.start * 1000)} → ${dateTime(startMs + w.end * 1000)} (${duration(w.end - w.start)} of ${duration(total)}).`;
    for (const c of chips) {
      const d = Number(c.dataset.day);
      c.classList.toggle('active', Math.abs(w.start - d * DAY) < 1 && Math.abs(w.end - Math.min(total, (d + 1) * DAY)) < 1);
    }
  };
  update(win);
  return { node, update, busy: (b) => node.classList.toggle('busy', b) };
}

function kpiSection(run, network, scope) {
  const k = run.kpis;
  if (!k) return section('KPIs of the whole run', h('p', { class: 'empty' }, 'No KPIs.'));
  const receiving = Object.fromEntries(network.structures.map((s) => [s.label, s.receiving]));
  // the units the API names beside the KPIs (a string, or a mapping for continuity), as shown
  const units = run.kpi_units || {};
  const unit = (key, entry) => {
    const u = units[key];
    return shownUnit(u && typeof u === 'object' ? u[entry] : u);
  };
  const cso = h(
    'table',
    { class: 'data kpi', id: 'kpi-cso' },
    h('caption', {}, 'CSO volume per structure'),
    h('thead', {}, h('tr', {}, h('th', {}, 'structure'), h('th', {}, 'receiving water'), h('th', { class: 'num' }, `CSO volume (${unit('cso')})`))),
    h('tbody', {}, Object.entries(k.cso).map(([label, v]) => h('tr', { dataset: { row: label } }, h('th', { scope: 'row' }, label), h('td', {}, receiving[label] || ''), h('td', { class: 'num' }, volume(v))))),
  );
  const t = run.timings || {};
  const other = Object.entries(k.other_flooding || {});
  const totals = kvTable([
    ['River', volume(k.river), unit('river')],
    ['Creek', volume(k.creek), unit('creek')],
    ['Total CSO', volume(k.total), unit('total')],
    ['WWTP volume', volume(k.wwtp), unit('wwtp')],
    ['weighted cost (2 · CSO − WWTP)', volume(k.weighted_cost), unit('weighted_cost')],
    ['other flooding', other.length ? other.map(([n, v]) => `${n} ${volume(v)}`).join(', ') : '0', unit('other_flooding')],
    ['SWMM continuity error', k.continuity && k.continuity.continuity_error_pct !== undefined ? num(k.continuity.continuity_error_pct, 3) : 'n/a', unit('continuity', 'continuity_error_pct')],
  ], 'kv kpi');
  totals.id = 'kpi-totals';
  const timings = kvTable([
    ['wall time', num(t.wall_s, 2), 's'],
    ['solver', num(t.solver_s, 2), 's'],
    ['SWMM', num(t.swmm_s, 2), 's'],
    ['control steps', num(t.steps), ''],
    ['solves', num(t.solves), ''],
  ], 'kv');
  timings.id = 'kpi-timings';
  return section('KPIs of the whole run', scope, h('div', { class: 'kpi-grid' }, cso, h('div', {}, totals, h('h3', {}, 'Timings'), timings)));
}

