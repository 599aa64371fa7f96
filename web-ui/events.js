// Feedback where the hands are: the answer to a command is written next to
// the control that sent it (its form's <output>), into the floating banner
// under the bar (which never moves the page) and into the event log, which
// keeps the last entries for as long as the tab is open.

const $ = (id) => document.getElementById(id);
const LOG_ENTRIES = 200;
let bannerTimer = null;

function clock() {
  const d = new Date();
  return d.toTimeString().slice(0, 8);
}

/// kind: "ok" (done), "bad" (refused, failed) or "info" (just so you know).
/// `where`: the id of the <output> beside the control that sent the command.
/// `action`: {label, run} a button that does what the message advises.
export function say(text, kind = "bad", where = null, action = null) {
  log(text, kind);
  banner(text, kind, action);
  if (where) {
    const out = $(where);
    if (out) {
      out.textContent = text;
      out.className = "feedback " + kind;
      if (action) out.append(" ", button(action, "feedback-action"));
    }
  }
}

function button(action, id) {
  const b = document.createElement("button");
  b.id = id;
  b.type = "button";
  b.textContent = action.label;
  b.addEventListener("click", () => { $("message").hidden = true; action.run(); });
  return b;
}

function banner(text, kind, action) {
  const m = $("message");
  m.textContent = text;
  m.className = "message " + kind;
  if (action) m.append(" ", button(action, "message-action"));
  m.hidden = false;
  clearTimeout(bannerTimer);
  bannerTimer = setTimeout(() => { m.hidden = true; }, kind === "bad" ? 15000 : 4000);
}

/// Into the event log only (what the fleet did: missions ending, links lost).
export function log(text, kind = "info") {
  const ol = $("events");
  if (!ol) return;
  const li = document.createElement("li");
  li.className = kind;
  const t = document.createElement("time");
  t.textContent = clock();
  li.append(t, " ", text);
  ol.prepend(li);
  while (ol.children.length > LOG_ENTRIES) ol.lastChild.remove();
}

/// Mark a field the server (or the page) refused, with the reason as its
/// title and in its form's <output>; cleared as soon as it is edited.
export function markInvalid(input, why) {
  input.setAttribute("aria-invalid", "true");
  input.title = why;
  input.addEventListener("input", () => { input.removeAttribute("aria-invalid"); input.title = ""; }, { once: true });
}

export function clearInvalid(form) {
  for (const i of form.querySelectorAll("[aria-invalid]")) { i.removeAttribute("aria-invalid"); i.title = ""; }
}
