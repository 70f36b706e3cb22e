// Thin client of the quadsat REST API. Every failure becomes an ApiError that carries the HTTP
// status and the server's per-field errors ({field, message}, field a dotted path).

export class ApiError extends Error {
  constructor(status, detail, errors = []) {
    super(detail || `HTTP ${status}`);
    this.status = status;
    this.errors = errors;
  }
}

let token = null;
try {
  token = sessionStorage.getItem("quadsat.token");
} catch (_) {
  token = null;
}

/** Use an API token (servers started with QUADSAT_API_TOKEN); kept for this browser tab only. */
export function setToken(value) {
  token = value || null;
  try {
    if (token) sessionStorage.setItem("quadsat.token", token);
    else sessionStorage.removeItem("quadsat.token");
  } catch (_) {
    /* storage disabled: keep it in memory */
  }
}

const reachabilityListeners = [];
let reachable = null;

/** Call `fn(reachable, message)` whenever a request finds the server reachable after not, or the reverse. */
export function onReachability(fn) {
  reachabilityListeners.push(fn);
}

function reachability(ok, message = "") {
  if (ok === reachable) return;
  reachable = ok;
  for (const fn of reachabilityListeners) fn(ok, message);
}

function headers(extra = {}) {
  const h = { Accept: "application/json", ...extra };
  if (token) h.Authorization = `Bearer ${token}`;
  return h;
}

// FastAPI's own 422 (request parsing) lists {loc, msg}; the quadsat handlers answer
// {detail, errors: [{field, message}]}. Both become [{field, message}].
function normaliseErrors(body) {
  if (body && Array.isArray(body.errors)) return body.errors;
  if (body && Array.isArray(body.detail)) {
    return body.detail.map((e) => ({
      field: (e.loc || []).filter((p) => p !== "body").join("."),
      message: e.msg || String(e),
    }));
  }
  return [];
}

async function request(method, path, body, { signal, raw = false } = {}) {
  const init = { method, headers: headers(body === undefined ? {} : { "Content-Type": "application/json" }), signal };
  if (body !== undefined) init.body = JSON.stringify(body);
  let response;
  try {
    response = await fetch(path, init);
  } catch (err) {
    if (err.name === "AbortError") throw err;
    reachability(false, err.message);
    throw new ApiError(0, `cannot reach the server (${err.message})`);
  }
  reachability(true);
  if (raw && response.ok) return response;
  const text = await response.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch (_) {
      data = null;
    }
  }
  if (!response.ok) {
    const detail = data && typeof data.detail === "string" ? data.detail : `${response.status} ${response.statusText}`;
    throw new ApiError(response.status, detail, normaliseErrors(data));
  }
  return data;
}

export const api = {
  get: (path, opts) => request("GET", path, undefined, opts),
  post: (path, body, opts) => request("POST", path, body, opts),
  del: (path, opts) => request("DELETE", path, undefined, opts),
  raw: (path, opts) => request("GET", path, undefined, { ...opts, raw: true }),
};
