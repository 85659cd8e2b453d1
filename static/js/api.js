// @ts-check
// The server's HTTP API: the token and this viewer's client id on every call, JSON in and out,
// and one way to read any error answer.

const TOKEN_KEY = "fintwin-token";
const hash = new URLSearchParams(location.hash.slice(1));
const fromHash = hash.get("token");
if (fromHash) {
  sessionStorage.setItem(TOKEN_KEY, fromHash);
  history.replaceState(null, "", location.pathname + location.search);   // out of the address bar
}
export const token = sessionStorage.getItem(TOKEN_KEY) || "";

let clientId = "";      // the id the server gave this viewer (hello.client_id); "" until it said hello
let clientSecret = "";  // ... and the secret that proves it (hello.client_secret): never shown, never shared
export function setClientId(id, secret) {
  clientId = id;
  clientSecret = secret;
  sessionStorage.setItem("fintwin-client", id);     // this tab's scripts and benchmarks read them here
  sessionStorage.setItem("fintwin-secret", secret);
}

function headers(json) {
  const h = {};
  if (clientId) {
    h["X-Fintwin-Client"] = clientId;
    h["X-Fintwin-Secret"] = clientSecret;
  }
  if (token) h.Authorization = "Bearer " + token;
  if (json) h["Content-Type"] = "application/json";
  return h;
}

/**
 * @typedef {Object} Answer
 * @property {boolean} ok
 * @property {number} status - HTTP status (0: the server did not answer)
 * @property {*} data - the JSON body, or null
 */

/**
 * Call the API. Never throws: a network failure is `{ok: false, status: 0}`.
 * @param {string} method
 * @param {string} path
 * @param {*} [body] - JSON, or a FormData
 * @returns {Promise<Answer>}
 */
export async function api(method, path, body) {
  const form = body instanceof FormData;
  let res;
  try {
    res = await fetch(path, { method, headers: headers(body !== undefined && !form),
                              body: body === undefined ? undefined : form ? body : JSON.stringify(body) });
  } catch {
    return { ok: false, status: 0, data: { detail: { msg: "the server is unreachable" } } };
  }
  let data = null;
  if (res.status !== 204) {
    try { data = await res.json(); } catch { data = null; }
  }
  return { ok: res.ok, status: res.status, data };
}

/**
 * The fields a 422 names (`loc` without "body"), with their messages.
 * @param {Answer} res
 * @returns {Array<{field: string, path: Array<string|number>, msg: string, input: *}>}
 */
export function fieldErrors(res) {
  const d = res.data && res.data.detail;
  if (res.status !== 422 || !Array.isArray(d)) return [];
  return d.map(e => {
    const path = (e.loc || []).filter((x, i) => !(i === 0 && x === "body"));
    return { field: String(path[0] ?? ""), path, msg: String(e.msg || "invalid"), input: e.input };
  });
}

/** One line for any error answer. */
export function errorText(res) {
  const d = res.data && res.data.detail;
  if (Array.isArray(d)) {
    return d.map(e => {
      const where = (e.loc || []).filter((x, i) => !(i === 0 && x === "body")).join(".");
      return where ? `${where}: ${e.msg}` : String(e.msg);
    }).join("; ");
  }
  if (d && d.msg) return String(d.msg);
  if (typeof d === "string") return d;
  return res.status ? `HTTP ${res.status}` : "the server is unreachable";
}

/** The websocket's URL (a readable prefix for the id the server assigns). With `resume`, this
 * page's own id and secret (held in this module, never read back from sessionStorage, which a
 * duplicated tab copies): the server gives this viewer back its id, control and replay if it
 * comes back within its grace period (app/views.py). */
export function liveUrl(resume = false) {
  const q = new URLSearchParams({ client: "dash" });
  if (resume && clientId && clientSecret) { q.set("resume", clientId); q.set("secret", clientSecret); }
  if (token) q.set("token", token);
  return `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/live?${q}`;
}

/** The file name in a Content-Disposition header (RFC 5987 `filename*` first). */
export function dispositionName(header) {
  if (!header) return null;
  const star = /filename\*\s*=\s*UTF-8''([^;]+)/i.exec(header);
  if (star) {
    try { return decodeURIComponent(star[1].trim()); } catch { /* fall through to filename= */ }
  }
  const plain = /filename\s*=\s*"([^"]*)"/i.exec(header) || /filename\s*=\s*([^;]+)/i.exec(header);
  return plain ? plain[1].trim() : null;
}

/**
 * Download a file the server names (Content-Disposition); errors come back as text.
 * @param {string} path
 * @returns {Promise<string|null>} null when saved, else the reason it was not
 */
export async function download(path) {
  let res;
  try {
    res = await fetch(path, { headers: headers(false) });
  } catch {
    return "the server is unreachable";
  }
  if (!res.ok) {
    let data = null;
    try { data = await res.json(); } catch { data = null; }
    return errorText({ ok: false, status: res.status, data });
  }
  const name = dispositionName(res.headers.get("content-disposition")) || "fintwin-download";
  const url = URL.createObjectURL(await res.blob());
  const a = document.createElement("a");
  a.href = url;
  a.download = name.replace(/[\\/]/g, "_");
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  return null;
}
