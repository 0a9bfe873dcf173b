// Building DOM nodes without innerHTML: every text from the server goes in as a text node.

/**
 * h('div', {class: 'card', onclick: fn, dataset: {id: 3}}, 'text', child, [more, children])
 * Attributes: class, text, on<event>, dataset, hidden/disabled/checked/... (booleans),
 * anything else via setAttribute. Children: nodes, strings, numbers, arrays; null/false skipped.
 */
export function h(tag, attrs = {}, ...children) {
  const el = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === 'class') el.className = Array.isArray(value) ? value.filter(Boolean).join(' ') : value;
    else if (key === 'text') el.textContent = String(value);
    else if (key === 'dataset') Object.assign(el.dataset, value);
    else if (key.startsWith('on') && typeof value === 'function') {
      el.addEventListener(key.slice(2), value);
    } else if (value === true) el.setAttribute(key, '');
    else if (key === 'value' && 'value' in el) el.value = String(value);
    else el.setAttribute(key, String(value));
  }
  append(el, children);
  return el;
}

export function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

export function clear(el) {
  while (el.firstChild) el.removeChild(el.firstChild);
  return el;
}

/** Replace the children of el. */
export function fill(el, ...children) {
  clear(el);
  return append(el, children);
}

/** A <select> with options [{value, label}] or plain strings. */
export function select(attrs, options, selected) {
  const el = h('select', attrs);
  for (const opt of options) {
    const o = typeof opt === 'object' ? opt : { value: opt, label: opt };
    const node = h('option', { value: o.value }, o.label ?? o.value);
    if (String(o.value) === String(selected ?? '')) node.selected = true;
    el.append(node);
  }
  return el;
}

/** A labelled form field: <div class="field" data-field=name><label>..</label>control<p class="field-error"></p></div> */
export function field(label, control, { name, hint, unit } = {}) {
  const id = control.id || `f-${name || Math.random().toString(36).slice(2)}`;
  control.id = id;
  if (name && !control.name) control.name = name;
  return h(
    'div',
    { class: 'field', dataset: { field: name || '' } },
    h('label', { for: id }, label, unit ? h('span', { class: 'unit' }, ` (${unit})`) : null),
    control,
    hint ? h('p', { class: 'hint' }, hint) : null,
    h('p', { class: 'field-error', role: 'alert', hidden: true }),
  );
}

/** Show the 422 problems of a form next to the fields they name; returns the unplaced ones. */
export function showFieldErrors(form, problems) {
  clearFieldErrors(form);
  const rest = [];
  for (const p of problems) {
    const parts = String(p.field || '').split('.');
    let slot = null;
    for (let n = parts.length; n > 0 && !slot && parts[0]; n -= 1) {
      const name = parts.slice(0, n).join('.');
      slot = form.querySelector(`.field[data-field="${CSS.escape(name)}"] .field-error`);
    }
    if (slot) {
      slot.hidden = false;
      slot.textContent = slot.textContent ? `${slot.textContent}; ${p.msg}` : p.msg;
      slot.closest('.field').classList.add('invalid');
    } else rest.push(p);
  }
  return rest;
}

export function clearFieldErrors(form) {
  for (const slot of form.querySelectorAll('.field-error')) {
    slot.hidden = true;
    slot.textContent = '';
  }
  for (const f of form.querySelectorAll('.field.invalid')) f.classList.remove('invalid');
}

/** Save text as a file (CSV exports). */
export function download(filename, text, type = 'text/csv') {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = h('a', { href: url, download: filename, hidden: true });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10_000);
}
