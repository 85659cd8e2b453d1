// The server's HTTP API: token and client id on every call, JSON in and out.
const params = new URLSearchParams(location.hash.slice(1));
if (params.get("token")) sessionStorage.setItem("fintwin-token", params.get("token"));
export const token = sessionStorage.getItem("fintwin-token") || "";
export const clientId = sessionStorage.getItem("fintwin-client") ||
  (() => { const id = "tab-" + Math.random().toString(36).slice(2, 10); sessionStorage.setItem("fintwin-client", id); return id; })();

export async function api(method, path, body) {
  const headers = { "X-Fintwin-Client": clientId };
  if (token) headers["Authorization"] = "Bearer " + token;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  let res;
  try {
    res = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  } catch (err) {
    return { ok: false, status: 0, data: { detail: { msg: "the server is unreachable" } } };
  }
  let data = null;
  try { data = await res.json(); } catch { data = null; }
  return { ok: res.ok, status: res.status, data };
}

// One line for any error answer: FastAPI 422 lists, or {detail: {msg}}.
export function errorText(res) {
  const d = res.data && res.data.detail;
  if (Array.isArray(d)) return d.map(e => `${(e.loc || []).filter(x => x !== "body").join(".")}: ${e.msg}`).join("; ");
  if (d && d.msg) return d.msg;
  if (typeof d === "string") return d;
  return `HTTP ${res.status}`;
}

export function liveUrl() {
  const q = new URLSearchParams({ client: clientId });
  if (token) q.set("token", token);
  return `${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/live?${q}`;
}
