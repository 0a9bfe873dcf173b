// The network's schematic as SVG, drawn from its description (GET /networks: tanks, outlets,
// structures, receiving waters and the topology): tanks in columns by how far upstream of the
// treatment plant they are, outlets as arrows with their flow and setting, overflow structures
// as dashed links to their receiving waters with the spill expected over the horizon.

import { flow, num, UNIT, volume } from '../format.js';

const NS = 'http://www.w3.org/2000/svg';
const COL = 250;
const ROW = 96;
const TW = 112;
const TH = 62;
const PAD = 24;

function s(tag, attrs = {}, ...children) {
  const el = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs)) if (v !== null && v !== undefined) el.setAttribute(k, String(v));
  for (const c of children.flat()) if (c !== null && c !== undefined) el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  return el;
}

/** Column (0 = most upstream) and row of each tank. */
function layout(network) {
  const names = new Set(network.tanks.map((t) => t.name));
  const byName = Object.fromEntries(network.tanks.map((t) => [t.name, t]));
  const depth = {};
  const depthOf = (n, seen = new Set()) => {
    if (depth[n] !== undefined) return depth[n];
    const t = byName[n];
    const d = t && names.has(t.downstream) && !seen.has(n) ? depthOf(t.downstream, seen.add(n)) + 1 : 0;
    depth[n] = d;
    return d;
  };
  network.tanks.forEach((t) => depthOf(t.name));
  const maxD = Math.max(0, ...Object.values(depth));
  const rows = {};
  const pos = {};
  for (const t of network.tanks) {
    const col = maxD - depth[t.name];
    rows[col] = (rows[col] || 0) + 1;
    pos[t.name] = { col, row: rows[col] - 1 };
  }
  return { pos, cols: maxD + 1, rows: Math.max(1, ...Object.values(rows)) };
}

/** The schematic of ``network`` with ``rows`` (model.tankRows) and the plan's spills. */
export function schematic(network, rows, plan) {
  const { pos, cols, rows: nrows } = layout(network);
  const byTank = Object.fromEntries(rows.map((r) => [r.tank.name, r]));
  const others = network.structures.filter((st) => !byTank[st.node]);
  const waters = network.receiving_waters.map((w) => w.name);
  const width = PAD * 2 + (cols + 1) * COL;
  const yStruct = PAD + nrows * ROW + 10;
  const yWater = yStruct + (others.length ? 70 : 20);
  const height = yWater + 44 + PAD;
  const xy = {};
  for (const [n, p] of Object.entries(pos)) xy[n] = { x: PAD + p.col * COL, y: PAD + p.row * ROW };
  xy.__plant = { x: PAD + cols * COL, y: PAD + ((nrows - 1) * ROW) / 2 };
  const wx = (i) => PAD + ((i + 0.5) * (width - 2 * PAD)) / Math.max(1, waters.length) - TW / 2;
  waters.forEach((w, i) => { xy[`__water:${w}`] = { x: wx(i), y: yWater }; });
  others.forEach((st, i) => { xy[`__cso:${st.node}`] = { x: PAD + ((i + 0.5) * (width - 2 * PAD)) / others.length - 30, y: yStruct }; });
  const svg = s('svg', { viewBox: `0 0 ${width} ${height}`, width, height, class: 'schematic', id: 'now-schematic', role: 'img', 'aria-label': `schematic of ${network.name}` },
    s('defs', {}, s('marker', { id: 'arrow', viewBox: '0 0 10 10', refX: 9, refY: 5, markerWidth: 7, markerHeight: 7, orient: 'auto-start-reverse' }, s('path', { d: 'M0,0 L10,5 L0,10 z', class: 'sch-arrowhead' }))));
  const links = s('g', { class: 'sch-links' });
  const nodes = s('g', { class: 'sch-nodes' });
  const labels = s('g', { class: 'sch-labels' }); // over every curve (each with a white halo)
  svg.append(links, labels, nodes);
  // outlets
  for (const r of rows) {
    const t = r.tank;
    const a = xy[t.name];
    const b = byTank[t.downstream] ? xy[t.downstream] : xy.__plant;
    const x1 = a.x + TW;
    const y1 = a.y + TH / 2;
    const x2 = b.x;
    const y2 = b.y + TH / 2;
    links.append(s('path', { d: `M${x1},${y1} C${x1 + 60},${y1} ${x2 - 50},${y2} ${x2 - 2},${y2}`, class: `sch-outlet${t.controlled ? ' controlled' : ''}`, 'marker-end': 'url(#arrow)' }));
    const head = `${t.orifice}${t.controlled && r.setting !== undefined ? ` · ${num(r.setting * 100, 0)} % open` : ' (fixed)'}`;
    const rate = r.flow !== null && r.flow !== undefined ? `${flow(r.flow)} ${UNIT.flow}` : '';
    labels.append(s('text', { x: x1 + 6, y: y1 - 6, class: 'sch-label', 'data-outlet': t.orifice }, head));
    if (rate) labels.append(s('text', { x: x1 + 6, y: y1 + 13, class: 'sch-label sch-flow', 'data-flow': t.orifice }, rate));
  }
  // overflow structures to their receiving waters
  const spill = (plan && plan.expected_cso) || {};
  for (const st of network.structures) {
    const v = spill[st.label];
    const hot = v !== undefined && v > 0.5;
    const amount = v !== undefined ? ` ${volume(v)} ${UNIT.volume}` : '';
    if (byTank[st.node]) {
      // a tank's own overflow: a short stub under it, named with its receiving water
      const a = xy[st.node];
      links.append(s('path', { d: `M${a.x + 14},${a.y + TH} l0,16`, class: `sch-overflow${hot ? ' hot' : ''}` }));
      labels.append(s('text', { x: a.x + 20, y: a.y + TH + 15, class: `sch-spill${hot ? ' hot' : ''}`, 'data-structure': st.label }, `overflow → ${st.receiving}:${amount}`));
      continue;
    }
    const a = xy[`__cso:${st.node}`];
    const b = xy[`__water:${st.receiving}`];
    if (!a || !b) continue;
    links.append(s('path', { d: `M${a.x + 30},${a.y + 24} L${b.x + TW / 2},${b.y}`, class: `sch-overflow${hot ? ' hot' : ''}` }));
    labels.append(s('text', { x: a.x + 30, y: a.y - 4, 'text-anchor': 'middle', class: `sch-spill${hot ? ' hot' : ''}`, 'data-structure': st.label }, `${amount.trim() || ' '}`));
  }
  for (const r of rows) nodes.append(tankNode(r, xy[r.tank.name]));
  nodes.append(s('g', { class: 'sch-plant' }, s('rect', { x: xy.__plant.x, y: xy.__plant.y, width: TW, height: TH, rx: 30 }), s('text', { x: xy.__plant.x + TW / 2, y: xy.__plant.y + TH / 2 + 4, 'text-anchor': 'middle' }, network.wwtp_outfall || 'WWTP')));
  for (const st of others) {
    const p = xy[`__cso:${st.node}`];
    nodes.append(s('g', { class: 'sch-cso' }, s('rect', { x: p.x, y: p.y, width: 60, height: 24, rx: 4 }), s('text', { x: p.x + 30, y: p.y + 16, 'text-anchor': 'middle' }, st.label)));
  }
  waters.forEach((w) => {
    const p = xy[`__water:${w}`];
    nodes.append(s('g', { class: 'sch-water', 'data-water': w }, s('rect', { x: p.x, y: p.y, width: TW, height: 30, rx: 15 }), s('text', { x: p.x + TW / 2, y: p.y + 20, 'text-anchor': 'middle' }, w)));
  });
  return svg;
}

function tankNode(r, p) {
  const pct = r.fill === null ? null : Math.max(0, Math.min(100, r.fill));
  const inner = pct === null ? 0 : ((TH - 4) * pct) / 100;
  const text = r.fill === null ? 'no data' : `${num(r.fill, 0)} %${r.source === 'estimated' ? ' est.' : ''}`;
  return s('g', {
    class: `sch-tank state-${r.state}`, 'data-tank': r.tank.name, 'data-state': r.state,
    'data-fill': r.fill === null ? '' : r.fill.toFixed(1), 'data-source': r.source,
  },
  s('title', {}, `${r.tank.name}: ${r.fill === null ? 'no level' : `${volume(r.volume)} of ${volume(r.tank.max_volume)} ${UNIT.volume} (${r.source})`}`),
  s('rect', { x: p.x, y: p.y, width: TW, height: TH, rx: 6, class: 'sch-shell' }),
  s('rect', { x: p.x + 2, y: p.y + TH - 2 - inner, width: TW - 4, height: inner, rx: 4, class: 'sch-level' }),
  s('text', { x: p.x + 8, y: p.y + 18, class: 'sch-name' }, r.tank.name),
  s('text', { x: p.x + TW - 8, y: p.y + 18, 'text-anchor': 'end', class: 'sch-fill' }, text),
  s('text', { x: p.x + 8, y: p.y + TH - 8, class: 'sch-sub' }, `max ${volume(r.tank.max_volume)} ${UNIT.volume}`));
}
