// What every chart shares: Plotly (served by the backend, loaded on the first draw), the layout defaults, small-multiple
// grids, uncertainty bands and the time axes. One file per chart builds on this.

import { alpha } from '../colors.js';
import { loadPlotly } from '../plotly.js';

export const FONT = {
  family: 'system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif',
  size: 12,
  color: '#1f2933',
};

export const CONFIG = {
  displaylogo: false,
  responsive: true,
  // toImage needs data: images, which the page's Content-Security-Policy does not allow
  modeBarButtonsToRemove: ['toImage', 'lasso2d', 'select2d', 'autoScale2d'],
};

/** Plotly, loaded on the first chart (see ../plotly.js). */
export function plotly() {
  return loadPlotly();
}

export function baseLayout(extra = {}) {
  return {
    font: FONT,
    margin: { l: 64, r: 16, t: 36, b: 48 },
    paper_bgcolor: '#ffffff',
    plot_bgcolor: '#ffffff',
    hovermode: 'x unified',
    legend: { orientation: 'h', x: 0, xanchor: 'left', y: -0.12, yanchor: 'top' },
    ...extra,
  };
}

export function axis(title, extra = {}) {
  return {
    title: { text: title, standoff: 6 },
    automargin: true,
    showline: true,
    linecolor: '#9aa5b1',
    gridcolor: '#e4e7eb',
    zeroline: false,
    ticks: 'outside',
    ...extra,
  };
}

export function timeAxis(title = 'time (UTC)', extra = {}) {
  return axis(title, { type: 'date', hoverformat: '%Y-%m-%d %H:%M', ...extra });
}

/**
 * Axes of a small-multiple grid of n panels in `cols` columns: {layout, refs} where refs[i] is
 * {x: 'x2', y: 'y2', xaxis: 'xaxis2', yaxis: 'yaxis2'} and each panel has a heading.
 * The x axes all follow the first one (zoom one, zoom all).
 */
export function grid(n, colsWide, { titles = [], xAxis, yAxis, gapX = 0.08, gapY: gapWide = 0.16 } = {}) {
  // narrow screens (a tablet at 800 px): one column, the panels stacked, each as tall as before
  const cols = narrowScreen() ? 1 : colsWide;
  const rows = Math.ceil(n / cols);
  const gapY = cols === colsWide || rows < 2 ? gapWide : Math.min(gapWide, 0.3 / (rows - 1));
  const w = (1 - gapX * (cols - 1)) / cols;
  const hgt = (1 - gapY * (rows - 1)) / rows;
  const layout = { annotations: [] };
  const refs = [];
  for (let i = 0; i < n; i += 1) {
    const r = Math.floor(i / cols);
    const c = i % cols;
    const k = i === 0 ? '' : String(i + 1);
    const x0 = c * (w + gapX);
    const y1 = 1 - r * (hgt + gapY);
    const lastRow = r === rows - 1 || i + cols >= n;
    const xa = { ...(typeof xAxis === 'function' ? xAxis(i) : xAxis), domain: [x0, x0 + w] };
    if (i > 0) xa.matches = 'x';
    if (!lastRow) {
      xa.title = { text: '' };
      xa.showticklabels = false; // the panels below share this x axis and show its labels
    }
    xa.anchor = `y${k}`;
    const ya = { ...(typeof yAxis === 'function' ? yAxis(i) : yAxis), domain: [y1 - hgt, y1] };
    ya.anchor = `x${k}`;
    layout[`xaxis${k}`] = xa;
    layout[`yaxis${k}`] = ya;
    refs.push({ x: `x${k}`, y: `y${k}`, xaxis: `xaxis${k}`, yaxis: `yaxis${k}` });
    if (titles[i]) {
      layout.annotations.push({
        text: titles[i],
        xref: 'paper',
        yref: 'paper',
        x: x0,
        y: y1,
        xanchor: 'left',
        yanchor: 'bottom',
        showarrow: false,
        font: { size: 13, weight: 600 },
      });
    }
  }
  return { layout, refs, rows };
}

/** A filled band between lo and hi (one polygon; gaps where either is missing are skipped). */
export function band(x, lo, hi, color, name, extra = {}) {
  const xs = [];
  const los = [];
  const his = [];
  for (let i = 0; i < x.length; i += 1) {
    if (Number.isFinite(lo[i]) && Number.isFinite(hi[i])) {
      xs.push(x[i]);
      los.push(lo[i]);
      his.push(hi[i]);
    }
  }
  return {
    type: 'scatter',
    mode: 'lines',
    x: xs.concat(xs.slice().reverse()),
    y: his.concat(los.slice().reverse()),
    fill: 'toself',
    fillcolor: alpha(color, 0.18),
    line: { width: 0, color: alpha(color, 0) },
    hoverinfo: 'skip',
    name,
    ...extra,
  };
}

/** A horizontal line over the whole x range of one panel, with its label on the line. */
export function hline(y, { xref = 'x', yref = 'y', color = '#B00020', label } = {}) {
  const axisRef = `${xref} domain`;
  return {
    shape: {
      type: 'line',
      xref: axisRef,
      x0: 0,
      x1: 1,
      yref,
      y0: y,
      y1: y,
      line: { color, width: 1.5, dash: 'dash' },
    },
    annotation: label
      ? {
          xref: axisRef,
          x: 1,
          xanchor: 'right',
          yref,
          y,
          yanchor: 'bottom',
          text: label,
          showarrow: false,
          font: { color, size: 11 },
        }
      : null,
  };
}

/**
 * The x values (ms since 1970) of a trace series of the API: its ISO UTC `times`, or
 * startMs + t when a series has none (a run not on a shipped event).
 */
export function dates(series, startMs) {
  if (series.times) return series.times.map((iso) => Date.parse(iso));
  return series.t.map((t) => startMs + t * 1000);
}

export function nulls(values) {
  return values.map((v) => (v === null || v === undefined || !Number.isFinite(v) ? null : v));
}

/** true on screens up to 900 px wide, where the small multiples stack in one column. */
export function narrowScreen() {
  return typeof window.matchMedia === 'function' && window.matchMedia('(max-width: 900px)').matches;
}

/** The panels (distinct y domains) of a layout, stacked one above the other. */
function stackedPanels(layout) {
  const xs = new Set();
  const ys = new Set();
  for (const [k, v] of Object.entries(layout)) {
    if (/^xaxis\d*$/.test(k) && v && v.domain) xs.add(v.domain.join(','));
    if (/^yaxis\d*$/.test(k) && v && v.domain) ys.add(v.domain.join(','));
  }
  return xs.size === 1 ? ys.size : 0;
}

/** Draw (or redraw in place) a figure. */
export async function draw(div, traces, layout, config = {}) {
  const Plotly = await plotly();
  const rows = narrowScreen() ? stackedPanels(layout) : 0;
  if (rows > 1) layout = { ...layout, height: Math.max(layout.height || 0, 110 + rows * 210) };
  div.dataset.columns = rows > 1 ? '1' : '';
  await Plotly.react(div, traces, layout, { ...CONFIG, ...config });
  div.dataset.drawn = 'true';
  return div;
}

/** A chart's container (the chart module sets its height in the layout). */
export function chartDiv(id, className = 'chart') {
  const div = document.createElement('div');
  div.className = className;
  if (id) div.id = id;
  return div;
}

/** Roughly one point per pixel of the panel's width (the server keeps the peaks). */
export function pointsFor(div, columns = 1) {
  const w = div && div.clientWidth ? div.clientWidth : 900;
  return Math.max(200, Math.min(4000, Math.round(w / columns)));
}

/**
 * The y range and ticks of a volume axis printed in whole units (tickformat ',.0f') whose
 * values are all >= 0: never ticks at fractions (which would print as 0, 0, 0, 1, 1, 1); an axis
 * of zeros runs 0 to 5 in steps of 1.
 */
export function wholeUnitAxis(values) {
  const finite = values.filter((v) => Number.isFinite(v));
  const max = finite.length ? Math.max(0, ...finite) : 0;
  const top = max < 0.5 ? 5 : max * 1.2;
  const out = { range: [0, top], tickformat: ',.0f' };
  if (top <= 8) out.dtick = 1;
  return out;
}

/** true when no value is above ``eps`` (nothing to see but zeros, or no values at all). */
export function allZero(values, eps = 1e-9) {
  return !values.some((v) => Number.isFinite(v) && Math.abs(v) > eps);
}

/** An annotation in the middle of one panel (or the whole plot) saying it has nothing. */
export function emptyAnnotation(text, { xref = 'paper', yref = 'paper', x = 0.5, y = 0.5 } = {}) {
  return {
    text,
    xref,
    yref,
    x,
    y,
    xanchor: 'center',
    yanchor: 'middle',
    showarrow: false,
    font: { size: 13, color: '#52606d' },
    bgcolor: 'rgba(255,255,255,0.85)',
    name: 'empty-note',
  };
}

export function emptyNote(div, text) {
  div.replaceChildren();
  const p = document.createElement('p');
  p.className = 'empty';
  p.textContent = text;
  div.append(p);
}
