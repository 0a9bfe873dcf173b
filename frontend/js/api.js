// The REST client: the only module that talks to the server (the public API under /api/v1).
//
// Authentication: a person signs in (POST /auth/login); the server keeps the session in an
// HttpOnly cookie the browser sends by itself, and every POST, PUT or DELETE carries the
// session's CSRF token as X-CSRF-Token (kept in memory; after a reload asked again from GET
// /auth/me). A machine, or an advanced user, may use a bearer token instead, kept in
// sessionStorage for this tab's session; a token, when set, is sent in place of the cookie.
// When the server answers 401, the handler registered with onAuthNeeded() is asked once (all
// requests waiting at that moment share the one question): it signs in (SIGNED_IN) or gives a
// token, and the request is sent again; 403 (a read role or token used for a write) is not
// retried and surfaces as an ApiError with status 403.

export const BASE = '/api/v1';
const TOKEN_KEY = 'ccmpc.token';

export class ApiError extends Error {
  constructor(status, detail, { method = 'GET', path = '', retryAfter = null } = {}) {
    super(ApiError.describe(status, detail));
    this.name = 'ApiError';
    this.retryAfter = retryAfter;
    this.status = status;
    this.detail = detail;
    this.method = method;
    this.path = path;
  }

  /** The 422 problems ({loc, msg, row, column, field}); [] for other errors. */
  get problems() {
    return Array.isArray(this.detail) ? this.detail : [];
  }

  get isAuth() {
    return this.status === 401 || this.status === 403;
  }

  static describe(status, detail) {
    const text = Array.isArray(detail)
      ? detail.map((d) => d.msg).join('; ')
      : typeof detail === 'string'
        ? detail
        : '';
    const what = {
      0: 'The server cannot be reached',
      401: 'Not authorized (401)',
      403: 'Forbidden (403)',
      404: 'Not found (404)',
      409: 'Conflict (409)',
      413: 'Too large (413)',
      422: 'Rejected (422)',
      429: 'Too many failed sign-ins (429)',
      503: 'Service unavailable (503)',
    }[status] || `Error ${status}`;
    return text ? `${what}: ${text}` : what;
  }
}

// --- the token ---------------------------------------------------------------------------------

export function getToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY) || '';
  } catch {
    return '';
  }
}

export function setToken(token) {
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token.trim());
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage disabled: the token lasts until the page is left */
  }
  memoryToken = token ? token.trim() : '';
  for (const fn of tokenListeners) fn(currentToken());
}

let memoryToken = '';
const currentToken = () => getToken() || memoryToken;
const tokenListeners = new Set();
export function onTokenChange(fn) {
  tokenListeners.add(fn);
  return () => tokenListeners.delete(fn);
}

let authHandler = null;
let pendingAsk = null;

/** What the sign-in handler answers when a person has signed in (the cookie is set). */
export const SIGNED_IN = Symbol('signed in');

/** fn(reason, {hadToken}) -> Promise<string|SIGNED_IN|null>: sign the user in, or ask for a
 *  token (null = cancelled); hadToken: this tab was using a token (ask for another one). */
export function onAuthNeeded(fn) {
  authHandler = fn;
}

/** Sign in or ask for a token (one dialog for every request that needs it right now). */
export function askToken(reason, { hadToken = Boolean(currentToken()) } = {}) {
  if (!authHandler) return Promise.resolve(null);
  if (!pendingAsk) {
    pendingAsk = Promise.resolve(authHandler(reason, { hadToken }))
      .then((token) => {
        if (token === SIGNED_IN) return token;
        if (token) setToken(token);
        return token || null;
      })
      .finally(() => {
        pendingAsk = null;
      });
  }
  return pendingAsk;
}

// --- a person's session ------------------------------------------------------------------------

let csrfToken = '';
const UNSAFE = new Set(['POST', 'PUT', 'PATCH', 'DELETE']);

/** The session's CSRF token: the one from the sign-in, else asked from GET /auth/me ('' when
 *  there is no session). */
async function sessionCsrf() {
  if (csrfToken) return csrfToken;
  try {
    const res = await fetch(BASE + '/auth/me', { headers: { Accept: 'application/json' }, cache: 'no-store' });
    if (res.ok) csrfToken = (await res.json()).csrf_token || '';
  } catch {
    /* the request itself will say what is wrong */
  }
  return csrfToken;
}

/** Who the caller is (GET /auth/me), or null: never asks anyone to sign in (the header's
 *  state); keeps the session's CSRF token. */
export async function whoAmI() {
  const headers = { Accept: 'application/json' };
  const token = currentToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  try {
    const res = await fetch(BASE + '/auth/me', { headers, cache: 'no-store' });
    if (!res.ok) return null;
    const me = await res.json();
    if (me.csrf_token) csrfToken = me.csrf_token;
    return me;
  } catch {
    return null;
  }
}

/** Sign in with a name and password: {name, role, scope, csrf_token, expires_at}; throws
 *  ApiError (401 wrong name or password, 429 locked or too many failures). */
export async function login(name, password) {
  let res;
  try {
    res = await fetch(BASE + '/auth/login', {
      method: 'POST',
      headers: { 'Content-Type': 'application/json', Accept: 'application/json' },
      body: JSON.stringify({ name, password }),
      cache: 'no-store',
    });
  } catch (exc) {
    throw new ApiError(0, String(exc.message || exc), { method: 'POST', path: '/auth/login' });
  }
  if (!res.ok) {
    const retryAfter = Number(res.headers.get('retry-after')) || null;
    throw new ApiError(res.status, await errorDetail(res), { method: 'POST', path: '/auth/login', retryAfter });
  }
  const me = await res.json();
  csrfToken = me.csrf_token;
  if (currentToken()) setToken(''); // a person signed in uses the session, not the tab's token
  else for (const fn of tokenListeners) fn(currentToken());
  return me;
}

/** End the session (the server clears the cookie). */
export async function logout() {
  const csrf = await sessionCsrf();
  try {
    await fetch(BASE + '/auth/logout', { method: 'POST', headers: csrf ? { 'X-CSRF-Token': csrf } : {}, cache: 'no-store' });
  } finally {
    csrfToken = '';
    for (const fn of tokenListeners) fn(currentToken());
  }
}

// --- requests ----------------------------------------------------------------------------------

function url(path, params) {
  const u = new URL(BASE + path, window.location.origin);
  for (const [k, v] of Object.entries(params || {})) {
    if (v === undefined || v === null || v === '') continue;
    u.searchParams.set(k, Array.isArray(v) ? v.join(',') : String(v));
  }
  return u.pathname + u.search;
}

async function errorDetail(res) {
  const type = res.headers.get('content-type') || '';
  try {
    if (type.includes('json')) return (await res.json()).detail;
    return (await res.text()).slice(0, 500);
  } catch {
    return '';
  }
}

/**
 * request('GET', '/runs', {params, json, body, as: 'json'|'text'}) -> parsed body.
 * Throws ApiError (status 0 when the server cannot be reached).
 */
export async function request(method, path, { params, json, body, as = 'json', signal } = {}) {
  const target = url(path, params);
  let asks = 0; // a refused token may be replaced a few times, then the 401 stands
  for (;;) {
    const headers = { Accept: as === 'text' ? 'text/csv, text/plain, */*' : 'application/json' };
    const token = currentToken();
    if (token) headers.Authorization = `Bearer ${token}`;
    else if (UNSAFE.has(method)) {
      const csrf = await sessionCsrf();
      if (csrf) headers['X-CSRF-Token'] = csrf;
    }
    let payload = body;
    if (json !== undefined) {
      headers['Content-Type'] = 'application/json';
      payload = JSON.stringify(json);
    }
    let res;
    try {
      res = await fetch(target, { method, headers, body: payload, signal, cache: 'no-store' });
    } catch (exc) {
      if (exc.name === 'AbortError') throw exc;
      throw new ApiError(0, String(exc.message || exc), { method, path });
    }
    if (res.status === 401 && asks < 3) {
      asks += 1;
      const detail = await errorDetail(res);
      if (currentToken() && currentToken() !== token) continue; // a new token arrived meanwhile
      if (!token) csrfToken = ''; // the session has ended
      const reason = token
        ? `The server refused the token: ${detail || 'unknown or revoked token'}.`
        : `Sign in to continue: ${detail || 'a sign-in is required'}.`;
      if (token && currentToken() === token) setToken('');
      const fresh = await askToken(reason, { hadToken: Boolean(token) });
      if (fresh) continue;
      throw new ApiError(401, detail, { method, path });
    }
    if (!res.ok) {
      const retryAfter = Number(res.headers.get('retry-after')) || null;
      throw new ApiError(res.status, await errorDetail(res), { method, path, retryAfter });
    }
    if (res.status === 204) return null;
    if (as === 'text') return res.text();
    return res.json();
  }
}

const get = (path, params, opts = {}) => request('GET', path, { params, ...opts });
const post = (path, json, params) => request('POST', path, { json, params });

const memo = new Map();
function once(key, fn) {
  if (!memo.has(key)) {
    const p = fn().catch((exc) => {
      memo.delete(key);
      throw exc;
    });
    memo.set(key, p);
  }
  return memo.get(key);
}

// --- the network the dashboard shows -------------------------------------------------------
// One of GET /networks' names, chosen in the header and kept in sessionStorage; '' = the
// service's default network (no ?network= is sent then).
const NETWORK_KEY = 'ccmpc.network';

export function currentNetwork() {
  try {
    return sessionStorage.getItem(NETWORK_KEY) || '';
  } catch {
    return '';
  }
}

export function setNetwork(name) {
  try {
    if (name) sessionStorage.setItem(NETWORK_KEY, name);
    else sessionStorage.removeItem(NETWORK_KEY);
  } catch {
    /* storage refused: the choice lasts until the page reloads */
  }
}

/** ``params`` with the chosen network's ``network`` (none for the default). */
function withNetwork(params = {}) {
  const name = currentNetwork();
  return name && params.network === undefined ? { ...params, network: name } : params;
}

/** The description of network ``name`` ('' or none: the chosen one). */
function networkNamed(name) {
  const n = name || currentNetwork();
  return once(`network:${n}`, () => (n ? get(`/networks/${encodeURIComponent(n)}`) : get('/network')));
}

export const api = {
  // network and health
  health: () => get('/health'),
  networks: () => once('networks', () => get('/networks')),
  /** The chosen network's description (tanks, outlets, structures, traces). */
  network: () => networkNamed(''),
  /** The description of the network ``name`` (a run's own network). */
  networkNamed,
  /** The names, labels, statuses, defaults and bounds the service owns (GET /vocabulary), asked
   *  once: read it through js/vocabulary.js. */
  vocabulary: () => once('vocabulary', () => get('/vocabulary')),
  events: (name) => {
    const n = name || currentNetwork();
    return once(`events:${n}`, () => get('/events', n ? { network: n } : undefined));
  },

  // forecasts
  forecasts: (params) => get('/forecasts', withNetwork(params)),
  forecast: (id) => get(`/forecasts/${id}`),
  forecastData: (id) => get(`/forecasts/${id}/data`),
  /** Upload a file (File or Blob) as multipart `file`; params: {kind, name, min_steps}. */
  uploadForecast(file, filename, params) {
    const form = new FormData();
    form.append('file', file, filename);
    return request('POST', '/forecasts', { body: form, params: withNetwork(params) });
  },

  // plans
  /** The newest plan of the chosen network, or null when it has none (GET /plans/latest
   *  answers 200 with null then: one request, no 404 on a first visit). */
  latestPlan: () => get('/plans/latest', withNetwork()),
  plan: (id) => get(`/plans/${id}`),
  plans: (params) => get('/plans', withNetwork(params)),
  createPlan: (body) => post('/plans', withNetwork(body)),

  // runs, jobs, sweeps
  runs: (params) => get('/runs', withNetwork(params)),
  run: (id) => get(`/runs/${id}`),
  /** Traces in a window: {names: [...], start, end (s after the start), maxPoints}. */
  traces: (id, { names, start, end, maxPoints, signal } = {}) =>
    get(
      `/runs/${id}/traces`,
      { names, start, end, max_points: maxPoints ? Math.max(4, Math.round(maxPoints)) : undefined },
      { signal },
    ),
  createRun: (body) => post('/runs', withNetwork(body)),
  job: (id) => get(`/jobs/${id}`),
  cancelJob: (id) => post(`/jobs/${id}/cancel`),
  sweeps: (params) => get('/sweeps', withNetwork(params)),
  sweep: (id) => get(`/sweeps/${id}`),
  createSweep: (body) => post('/sweeps', withNetwork(body)),
  cancelSweep: (id) => post(`/sweeps/${id}/cancel`),
  sweepTable: (id, format = 'json') =>
    get(`/sweeps/${id}/table`, { format }, { as: format === 'json' ? 'json' : 'text' }),
  compare: (ids, format = 'json') =>
    get('/compare', { runs: ids, format }, { as: format === 'json' ? 'json' : 'text' }),

  // --- live operations (the Now page's situational picture) of ``network``
  operationsCurrent: (network) => get('/operations/current', { network }),
  /** The settings in force on the network the operations loop runs ([operations] network). */
  operationsHome: () => get('/operations/current'),
  operationsHistory: (network, params = {}) => get('/operations/history', { network, ...params }),
  alarms: (network, params = {}) => get('/alarms', { network, ...params }),
  acknowledgeAlarm: (id) => post(`/alarms/${id}/acknowledge`, {}),
  observations: (network, params = {}) => get('/observations', { network, ...params }),
  observationsLatest: (network) => get('/observations/latest', { network }),
  ingestions: (params) => get('/ingestions', params),
  /** The newest plan of ``network``, or null when it has none (one request). */
  latestPlanOf: (network) => get('/plans/latest', { network }),
  /** Who the caller is ({name, kind: token|user|anonymous, by, scope, role, token_id,
   *  csrf_token, reads_open}). */
  me: () => get('/auth/me'),
};

// --- the operations loop's steps as they are made (GET /operations/events) ---------------------

/**
 * Follow the event stream of ``network``'s control steps (server-sent events) with fetch, so
 * that the tab's token goes in the Authorization header (an EventSource cannot send one; a
 * person's session cookie goes either way). ``onStep(event)`` for every `step` event (the
 * newest step first, then each new one: {network, step_id, time, valid_until, source, settings,
 * plan_id, fallback_reason}); ``onState('open' | 'closed' | 'off')``: the stream is up, down
 * (it connects again after the server's `retry`, longer while it keeps failing), or refused for
 * good (401, 403, 404: the page keeps polling). Returns a function that stops it.
 */
export function followSteps(network, onStep, onState = () => {}) {
  let stopped = false;
  let controller = null;
  let retryMs = 3000;
  let failures = 0;
  const target = url('/operations/events', { network });
  const dispatch = (block) => {
    let kind = 'message';
    const data = [];
    for (const line of block.split('\n')) {
      if (line.startsWith(':')) continue; // a comment: the keep-alive
      const i = line.indexOf(':');
      const field = i < 0 ? line : line.slice(0, i);
      const value = i < 0 ? '' : line.slice(i + 1).replace(/^ /, '');
      if (field === 'event') kind = value;
      else if (field === 'data') data.push(value);
      else if (field === 'retry' && /^\d+$/.test(value)) retryMs = Number(value);
    }
    if (kind !== 'step' || !data.length) return;
    try {
      onStep(JSON.parse(data.join('\n')));
    } catch (exc) {
      console.warn('a step event could not be read', exc);
    }
  };
  const connect = async () => {
    if (stopped) return;
    controller = new AbortController();
    const headers = { Accept: 'text/event-stream' };
    const token = currentToken();
    if (token) headers.Authorization = `Bearer ${token}`;
    try {
      const res = await fetch(target, { headers, signal: controller.signal, cache: 'no-store' });
      if ([401, 403, 404].includes(res.status)) {
        onState('off');
        return;
      }
      if (!res.ok || !res.body) throw new Error(`status ${res.status}`);
      onState('open');
      failures = 0;
      const reader = res.body.pipeThrough(new TextDecoderStream()).getReader();
      let buffer = '';
      for (;;) {
        const { value, done } = await reader.read();
        if (done) break;
        buffer += value.replace(/\r\n?/g, '\n');
        let end;
        while ((end = buffer.indexOf('\n\n')) >= 0) {
          dispatch(buffer.slice(0, end));
          buffer = buffer.slice(end + 2);
        }
      }
    } catch (exc) {
      if (stopped || exc.name === 'AbortError') return;
      failures += 1;
    }
    if (stopped) return;
    onState('closed');
    setTimeout(connect, Math.min(retryMs * 2 ** Math.min(failures, 4), 60000));
  };
  connect();
  return () => {
    stopped = true;
    if (controller) controller.abort();
  };
}

// --- what the token may do (GET /auth/me) ------------------------------------------------------

/** true when the current token may write (upload forecasts, make plans, launch runs); false for
 *  read, observe and operate tokens and when who the caller is cannot be told. */
export async function canWrite() {
  try {
    return (await api.me()).scope === 'write';
  } catch {
    return false;
  }
}
