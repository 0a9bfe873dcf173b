// Small components shared by the pages: errors, alerts, status badges, progress bars, tables.

import { askToken, ApiError } from './api.js';
import { h } from './dom.js';
import { duration, num } from './format.js';
import { isActive, isDone, isWaiting } from './vocabulary.js';

/** A visible error; 401/403 say what is wrong with the token and offer to enter another. */
export function errorBox(exc, { onRetry } = {}) {
  const status = exc instanceof ApiError ? exc.status : null;
  let title = 'Something went wrong';
  let hint = null;
  if (status === 401) {
    title = 'Not authorized (401)';
    hint = 'This server needs a bearer token for this. Create one on the server with: ccmpc token create --name you --scope read (or write).';
  } else if (status === 403) {
    title = 'Forbidden (403)';
    hint = 'Your token does not have the scope this needs. Writes (uploads, plans, runs) need a write token.';
  } else if (status === 429 || status === 503) {
    title = ApiError.describe(status, '');
    hint = exc.retryAfter ? `Try again in ${exc.retryAfter} s.` : 'Try again shortly.';
  } else if (status === 0) {
    title = 'The server cannot be reached';
  } else if (status) {
    title = ApiError.describe(status, '');
  }
  let detail = String(exc.message || exc);
  if (exc instanceof ApiError) {
    const d = exc.detail;
    detail = Array.isArray(d) ? d.map((p) => (p.field ? `${p.field}: ${p.msg}` : p.msg)).join('; ') : String(d || '');
  }
  const box = h(
    'div',
    { class: ['alert', 'alert-error', status === 401 || status === 403 ? 'alert-auth' : ''], role: 'alert', dataset: { status: status ?? '' } },
    h('strong', {}, title),
    detail ? h('p', { class: 'detail' }, detail) : null,
    hint ? h('p', { class: 'hint' }, hint) : null,
  );
  const actions = h('div', { class: 'actions' });
  if (status === 401 || status === 403) {
    actions.append(
      h('button', {
        type: 'button',
        class: 'btn',
        onclick: async () => {
          const token = await askToken(status === 403 ? 'Enter a token with the scope this needs.' : 'Enter a token.');
          if (token && onRetry) onRetry();
        },
      }, status === 403 ? 'Use a different token' : 'Enter a token'),
    );
  }
  if (onRetry && status !== 401 && status !== 403) {
    actions.append(h('button', { type: 'button', class: 'btn', onclick: onRetry }, 'Retry'));
  }
  if (actions.childNodes.length) box.append(actions);
  return box;
}

export function alertBox(kind, title, text, extra) {
  return h(
    'div',
    { class: ['alert', `alert-${kind}`], role: kind === 'error' || kind === 'danger' ? 'alert' : 'status' },
    h('strong', {}, title),
    text ? h('span', {}, ` ${text}`) : null,
    extra || null,
  );
}

export function statusBadge(status) {
  return h('span', { class: ['badge', `status-${status}`], dataset: { status } }, status);
}

/** A job's progress: <progress> and its text (percent, simulated time). */
export function progressBar(job) {
  // queued (or not started) is 0 %, whatever the job reports, so its bar looks empty
  const pct = isDone(job.status) ? 100 : isWaiting(job.status) ? 0 : Math.max(0, Math.min(100, job.progress || 0));
  const bar = h('progress', { max: 100, value: pct.toFixed(1), class: `job-progress status-${job.status}` });
  bar.setAttribute('aria-label', `progress ${pct.toFixed(0)} %`);
  // what is seen: a track and a fill as wide as the percent (set through the CSSOM: the CSP
  // allows no inline style attributes); the native <progress> stays for assistive technology
  const fillBar = h('span', { class: 'progress-fill' });
  fillBar.style.width = `${pct}%`;
  const track = h('span', { class: 'progress-track', 'aria-hidden': 'true' }, fillBar);
  const text = h('span', { class: 'progress-text' }, progressText(job, pct));
  return h('div', { class: 'progress', dataset: { job: job.id, status: job.status, progress: pct.toFixed(1), empty: pct === 0 ? 'true' : 'false' } }, bar, track, text);
}

export function progressText(job, pct = job.progress) {
  if (isWaiting(job.status)) return job.status;
  if (!isActive(job.status) && !isDone(job.status)) {
    // failed or cancelled, with the first line of its error (which may say the status itself)
    const error = job.error ? job.error.split('\n')[0].slice(0, 140) : '';
    return !error ? job.status : error.startsWith(job.status) ? error : `${job.status}: ${error}`;
  }
  const sim = job.sim_time ? ` · ${duration(job.sim_time)} simulated` : '';
  return `${num(pct, 0)} %${sim}`;
}

export function updateProgress(node, job) {
  const fresh = progressBar(job);
  node.replaceWith(fresh);
  return fresh;
}

/** A two-column table of [label, value, unit?]. */
export function kvTable(rows, className = 'kv') {
  return h(
    'table',
    { class: className },
    h('tbody', {}, rows.map(([k, v, unit]) => h('tr', {}, h('th', { scope: 'row' }, k), h('td', { class: 'num' }, v), unit !== undefined ? h('td', { class: 'unit' }, unit) : null))),
  );
}

export function loading(text = 'Loading…') {
  return h('p', { class: 'loading', role: 'status' }, text);
}

export function section(title, ...children) {
  return h('section', { class: 'card' }, title ? h('h2', {}, title) : null, ...children);
}

/** Previous/next for a Page {total, limit, offset}. */
export function pager(page, onOffset) {
  const { total, limit, offset } = page;
  const from = total ? offset + 1 : 0;
  const to = Math.min(total, offset + limit);
  return h(
    'div',
    { class: 'pager' },
    h('button', { type: 'button', class: 'btn small', disabled: offset <= 0, onclick: () => onOffset(Math.max(0, offset - limit)) }, '← newer'),
    h('span', {}, `${num(from)}–${num(to)} of ${num(total)}`),
    h('button', { type: 'button', class: 'btn small', disabled: offset + limit >= total, onclick: () => onOffset(offset + limit) }, 'older →'),
  );
}

/** A colour chip (set through the CSSOM: the CSP allows no inline style attributes). */
export function swatch(color) {
  const el = h('span', { class: 'swatch', 'aria-hidden': 'true' });
  if (color) el.style.backgroundColor = color;
  return el;
}

/** In place of a write form, for a token without the write scope (GET /auth/me). */
export function readOnlyNote(what) {
  return h(
    'section',
    { class: 'card read-only', id: 'read-only-note' },
    h('p', { class: 'muted' }, `${what} needs a token with the write scope; this token can read only. `,
      h('button', {
        type: 'button',
        class: 'btn small',
        onclick: async () => {
          const token = await askToken('Enter a token with the write scope.');
          if (token) window.dispatchEvent(new HashChangeEvent('hashchange'));
        },
      }, 'Use a write token')),
  );
}
