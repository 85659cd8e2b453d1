// @ts-check
// The model box: variants and profiles; it always shows what really predicts (status.model),
// never what the select was last set to: a refused change snaps back. Also the live refit's
// suggestions, as cards.
import { api, errorText } from "./api.js";
import { emit, on, state } from "./bus.js";
import { ask } from "./dialog.js";
import { $, $select, el, options, say, setText } from "./dom.js";
import { notify } from "./notices.js";
import { applyPerms } from "./perms.js";

/** @typedef {import('./stream-types.js').Suggestion} Suggestion */
/** @typedef {import('./stream-types.js').ModelState} ModelState */

export const PROFILE_NAME = /^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$/;
export const PROFILE_HINT = "1-64 letters, digits, _ . - (starting with a letter or digit)";

/** The select's value for a model state. */
function valueOf(m) {
  if (!m) return "";
  if (m.profile) return `profile:${m.profile}`;
  return `variant:${m.variant}`;
}

/** Reload the profiles (the model box, the what-if and the fit's "from" use them). */
export async function loadProfiles() {
  const res = await api("GET", "/api/profiles");
  if (!res.ok) return;
  state.profiles = res.data.profiles || [];
  state.variants = res.data.variants || [];
  state.profilesLoaded = true;
  emit("profiles", state.profiles);
}

/** Options of "a variant or a profile" selects.
 * @param {{extra?: Array<*>}} [opts] - options or groups before them */
export function modelChoices({ extra = [] } = {}) {
  return [...extra,
    { group: "variants", options: state.variants.map((v, i) => [`variant:${v}`, i === 0 ? `${v} (the paper's model)` : v]) },
    { group: "profiles", options: state.profiles.length
      ? state.profiles.map(p => [`profile:${p.name}`, p.broken ? `${p.name} (unreadable)` : p.name, !!p.broken])
      : [["", "no profiles yet", true]] }];
}

/** A choice ("variant:paper", "profile:x") as a request body. */
export function choiceBody(value) {
  const [kind, name] = [value.slice(0, value.indexOf(":")), value.slice(value.indexOf(":") + 1)];
  return kind === "profile" ? { profile: name } : { variant: name };
}

function show() {
  const m = state.status && state.status.model;
  const sel = $select("model-select");
  const value = valueOf(m);
  const extra = m && !m.profile && state.profilesLoaded && !state.variants.includes(m.variant)
    ? [[`variant:${m.variant}`, `${m.variant} (set by a script)`, true]]
    : m && m.profile && state.profilesLoaded && !state.profiles.some(p => p.name === m.profile)
      ? [[`profile:${m.profile}`, `${m.profile} (deleted; still predicts)`, true]] : [];
  const key = JSON.stringify([state.variants, state.profiles.map(p => p.name), extra]);
  if (sel.dataset.key !== key) {
    options(sel, modelChoices({ extra: extra.length ? [{ group: "now", options: extra }] : [] }));
    sel.dataset.key = key;
  }
  if (sel.value !== value) sel.value = value;
  if (m) {
    const on_ = Object.entries(m.flags || {}).filter(([, v]) => v).map(([k]) => k.replace(/_/g, " "));
    setText($("model-flags"), on_.length ? `extensions on: ${on_.join(", ")}` : "the paper's model, no extensions");
    setText($("model-state"), m.profile ? `model: ${m.profile} (${m.variant})` : `model: ${m.variant}`);
  }
}

function message(text, kind = "") {
  say($("model-msg"), text, kind);
}

async function change() {
  const sel = $select("model-select");
  const want = sel.value;
  show();                                      // the box shows what predicts until the server says otherwise
  if (!want) return;
  message("switching…");
  const res = await api("PUT", "/api/model", choiceBody(want));
  message(res.ok ? "" : `refused: ${errorText(res)}`, res.ok ? "" : "bad");
  show();
}

// --- the live refit's suggestions ------------------------------------------------------------
const dismissed = new Set();

/** @param {Suggestion} s */
function card(s) {
  const box = $("suggestions");
  if (dismissed.has(s.suggestion_id) || box.querySelector(`[data-id="${CSS.escape(s.suggestion_id)}"]`)) return;
  for (const old of box.querySelectorAll(".card")) old.remove();      // the newest offer replaces the older
  // a value at a bound of the fit (or a bias beyond a sensor's) is said on the card and on its button
  const caution = s.text.includes("CAUTION");
  const adopt = el("button", { type: "button", class: caution ? "" : "primary", dataset: { needs: "control" },
    text: caution ? "adopt anyway (see the caution)" : "adopt as profile" });
  const close = el("button", { type: "button", class: "icon", "aria-label": "dismiss the suggestion", text: "✕" });
  const msg = el("div", { class: "msg" });
  const node = el("div", { class: "card", dataset: { id: s.suggestion_id } },
    el("div", { class: "card-head" }, el("strong", { text: "the live refit suggests" }), close),
    el("p", { text: s.text, class: caution ? "bad" : "" }),
    el("p", { class: "note", text: `fitted to the last ${Math.round(s.window_s)} s, from ${s.based_on}` }),
    el("div", { class: "row" }, adopt), msg);
  close.addEventListener("click", () => { dismissed.add(s.suggestion_id); node.remove(); });
  adopt.addEventListener("click", async () => {
    const name = await ask({ title: "Adopt the suggestion", label: "profile name",
      text: "It is saved as a profile and predicts from now on.", pattern: PROFILE_NAME, hint: PROFILE_HINT,
      value: `live-${new Date().toISOString().slice(0, 16).replace(/[-:T]/g, "")}`, ok: "adopt" });
    if (!name) return;
    const res = await api("POST", `/api/suggestions/${encodeURIComponent(s.suggestion_id)}/adopt`, { name });
    if (res.ok) {
      dismissed.add(s.suggestion_id);
      node.remove();
      notify(`profile ${name} saved; it predicts now`);
      loadProfiles();
    } else {
      setText(msg, `not adopted: ${errorText(res)}`);
      msg.className = "msg bad";
    }
  });
  box.appendChild(node);
  applyPerms(node);
}

export function setupModel() {
  $("model-select").addEventListener("change", change);
  on("status", show);
  on("profiles", show);
  on("event", e => { if (e.kind === "model") { show(); if (e.profile) loadProfiles(); } });
  on("suggestion", card);
  on("hello", async () => {
    const res = await api("GET", "/api/suggestions");
    if (res.ok) for (const s of res.data.suggestions || []) card(s);
  });
}
