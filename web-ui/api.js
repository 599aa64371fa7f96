// The operator token and the REST client.
//
// The token comes in the URL fragment (#token=...), which browsers never send
// to a server; it is kept for this tab only (sessionStorage) and sent as
// "Authorization: Bearer ..." on every request. A token the gateway no longer
// takes (shoal restarted with a new one) is dropped: the page falls back to
// read access and says "token expired" until a new #token= is pasted, which is
// picked up without a reload.

const listeners = [];
export const auth = { token: null, expired: false };

/// Call `f()` whenever the token changes or expires.
export function onAuthChange(f) { listeners.push(f); }
function changed() { for (const f of listeners) f(auth); }

function takeTokenFromFragment() {
  const m = /(?:^|[#&])token=([^&]+)/.exec(location.hash);
  if (!m) return false;
  auth.token = decodeURIComponent(m[1]);
  auth.expired = false;
  try { sessionStorage.setItem("shoal-token", auth.token); } catch (_) {}
  // Out of the address bar (and of screenshots); kept for this tab.
  history.replaceState(null, "", location.pathname + location.search);
  return true;
}

export function readToken() {
  if (!takeTokenFromFragment()) {
    try { auth.token = sessionStorage.getItem("shoal-token"); } catch (_) {}
  }
  // Pasting a new URL into the tab changes only the fragment: no reload.
  window.addEventListener("hashchange", () => { if (takeTokenFromFragment()) changed(); });
  changed();
}

function expire() {
  auth.token = null;
  auth.expired = true;
  try { sessionStorage.removeItem("shoal-token"); } catch (_) {}
  changed();
}

export class ApiError extends Error {
  constructor(words, status, data) {
    super(words);
    this.status = status;
    // The request field at fault and, from the fence, a mission that fits.
    this.field = data && data.field;
    this.instead = data && data.instead;
    // Send `instead` this many seconds after the refusal, not at once.
    this.insteadAfterS = data && data.instead_after_s;
  }
}

export async function api(method, path, body) {
  const send = async () => {
    const headers = { "Accept": "application/json" };
    if (auth.token) headers["Authorization"] = "Bearer " + auth.token;
    if (body !== undefined) headers["Content-Type"] = "application/json";
    try {
      return await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    } catch (e) {
      throw new ApiError("The gateway cannot be reached (" + e.message + "). Is shoal running?", 0, null);
    }
  };
  let resp = await send();
  if (resp.status === 401 && auth.token) {
    // The gateway does not know this token (a restart made a new one).
    expire();
    if (method === "GET") resp = await send();    // reads need no token
  }
  const text = await resp.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (_) {}
  if (!resp.ok) {
    let words = (data && data.detail) ? data.detail : (text || resp.statusText);
    if (resp.status === 401) {
      words += auth.expired
        ? " The token has expired (shoal restarted?): paste the URL shoal printed (…/#token=…) into this tab."
        : " Open the dashboard with the URL that shoal printed (…/#token=…).";
    }
    throw new ApiError(words, resp.status, data);
  }
  return data;
}
