// The page's only door to the server: the public REST API and its event streams.
// A 401 asks for the API token, which is kept in this tab's session storage only.
// A link ending in #token=... (as `swarmlink up` prints it) hands the page its token:
// it is stored and taken out of the address bar at once.

export const API = "api/v1";
const TOKEN_KEY = "swarmlink.token";

const given = new URLSearchParams(location.hash.slice(1)).get("token");
if (given) {
  sessionStorage.setItem(TOKEN_KEY, given.trim());
  history.replaceState(null, "", location.pathname + location.search);
}

function headers(extra = {}) {
  const token = sessionStorage.getItem(TOKEN_KEY);
  return token ? { ...extra, Authorization: `Bearer ${token}` } : extra;
}

let asking = null;
function askToken() {
  // One dialog for every request that met a 401 at the same time.
  asking ??= new Promise((resolve) => {
    const dialog = document.getElementById("token-dialog");
    const input = document.getElementById("token-input");
    dialog.addEventListener("close", () => {
      if (input.value) sessionStorage.setItem(TOKEN_KEY, input.value.trim());
      input.value = "";
      asking = null;
      resolve();
    }, { once: true });
    dialog.showModal();
  });
  return asking;
}

/** fetch() with the token; on 401 asks for one and tries again. */
export async function request(path, options = {}) {
  for (;;) {
    const reply = await fetch(path, { ...options, headers: headers(options.headers) });
    if (reply.status !== 401) return reply;
    await askToken();
  }
}

/** JSON body of a request; throws an Error carrying the server's detail otherwise. */
export async function getJSON(path) {
  const reply = await request(path);
  if (!reply.ok) throw new Error(`${path}: ${reply.status} ${await reply.text()}`);
  return reply.json();
}

/** The server's error as text, naming the field for FastAPI's 422 lists. */
export function describeError(status, body) {
  const detail = body && body.detail !== undefined ? body.detail : body;
  if (Array.isArray(detail)) {
    return detail.map((d) => `${(d.loc || []).join(" › ")}: ${d.msg}`).join("\n");
  }
  return `${status}: ${typeof detail === "string" ? detail : JSON.stringify(detail)}`;
}

/**
 * Follow a server-sent-event stream with fetch (EventSource cannot send a token).
 * Calls onData with each parsed `data:` payload until the stream ends or signal aborts.
 */
export async function follow(path, onData, signal) {
  const reply = await request(path, { signal, headers: { Accept: "text/event-stream" } });
  if (!reply.ok) throw new Error(`${path}: ${reply.status}`);
  const reader = reply.body.pipeThrough(new TextDecoderStream()).getReader();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;
    buffer += value;
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut);
      buffer = buffer.slice(cut + 2);
      const data = block.split("\n").filter((l) => l.startsWith("data:"))
        .map((l) => l.slice(5).trimStart()).join("\n");
      if (data) onData(JSON.parse(data));
    }
  }
}

/** Mission actions (pause, resume, abort) that this server's OpenAPI schema offers. */
export async function missionActions() {
  const schema = await getJSON("openapi.json");
  return ["pause", "resume", "abort"].filter(
    (a) => schema.paths?.[`/${API}/missions/{mission_id}/${a}`]?.post,
  );
}
