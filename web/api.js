// The console's REST client: one place for the API's paths, the CSRF header and errors.

const BASE = "/api/v1";
let csrf = sessionStorage.getItem("exo_csrf");

export class ApiError extends Error {
  constructor(status, detail) {
    super(typeof detail === "string" ? detail : describe(detail));
    this.status = status;
    this.detail = detail;
  }
  /** FastAPI's 422 detail list as {field path: message}, the leading "body" dropped. */
  fieldErrors() {
    const out = {};
    if (!Array.isArray(this.detail)) return out;
    for (const item of this.detail) {
      const loc = (item.loc || []).filter((p, i) => !(i === 0 && (p === "body" || p === "query")));
      out[loc.join(".")] = item.msg;
    }
    return out;
  }
}

function describe(detail) {
  if (Array.isArray(detail)) return detail.map((d) => `${(d.loc || []).join(".")}: ${d.msg}`).join("; ");
  return JSON.stringify(detail);
}

export function setCsrf(token) {
  csrf = token;
  if (token) sessionStorage.setItem("exo_csrf", token);
  else sessionStorage.removeItem("exo_csrf");
}

export async function api(method, path, body) {
  return request(method, BASE + path, body);
}

/** The 3D views' own routes live beside the API, not under it (/viewer/…). */
export const viewerPost = (path, body) => request("POST", path, body);

/** POST a file's text as the request body itself (a custom routine's CSV or .mot). */
export const upload = (path, text, contentType) => request("POST", BASE + path, text, contentType);

async function request(method, url, body, rawType) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = rawType || "application/json";
  if (method !== "GET" && csrf) headers["X-CSRF-Token"] = csrf;
  const res = await fetch(url, {
    method, headers, credentials: "same-origin",
    body: body === undefined ? undefined : (rawType ? body : JSON.stringify(body)),
  });
  if (res.status === 204) return null;
  const type = res.headers.get("content-type") || "";
  const data = type.includes("json") ? await res.json() : await res.text();
  if (!res.ok) throw new ApiError(res.status, data && data.detail !== undefined ? data.detail : data);
  return data;
}

export const get = (path) => api("GET", path);
export const post = (path, body) => api("POST", path, body);
export const put = (path, body) => api("PUT", path, body);
export const patch = (path, body) => api("PATCH", path, body);

export function exportUrl(sessionId, kind) {
  return `${BASE}/sessions/${sessionId}/export/${kind}`;
}

export function liveSocketUrl(sessionId) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  return `${scheme}//${location.host}${BASE}/sessions/${sessionId}/live`;
}
