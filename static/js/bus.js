// @ts-check
// The page's shared state and a tiny publish/subscribe between the modules.
// Topics: "hello" (also after a reconnect: `state.resumed` says whether it kept this viewer's id),
// "status", "sample", "fins", "event", "replay", "fit", "suggestion",
// "online" (the websocket is open or not), "perm" (what this viewer may do changed),
// "profiles", "sessions", "gait-fields", "chart-gap", "stale" (no sample for a second, or back),
// "tab" (a drawer tab opened), "replay-state" (this tab starts or stops replaying).

/** @typedef {import('./stream-types.js').Status} Status */
/** @typedef {import('./stream-types.js').Hello} Hello */
/** @typedef {import('./stream-types.js').Replay} Replay */

export const state = {
  /** @type {Hello|null} */ hello: null,
  /** @type {Status|null} */ status: null,
  /** @type {Replay|null} this viewer's replay while one plays (null: live) */ replay: null,
  online: false,
  clientId: "",
  /** whether the latest hello kept this viewer's id (a reconnect within the server's grace period:
   * its control and replay were kept); false on the page's first hello and for a new identity */
  resumed: false,
  /** whether this viewer held control when its socket last closed */ heldWhenLost: false,
  /** @type {Array<Object>} GET /api/gait/fields */ fields: [],
  /** @type {Array<Object>} GET /api/profiles */ profiles: [],
  /** @type {Array<string>} GET /api/profiles: the built-in variants (the paper's model first) */ variants: [],
  /** @type {Array<Object>} GET /api/gait/fields: the joints a pose sets, with their limits */ joints: [],
  /** whether `profiles` has been fetched once (until then an unlisted profile is not "deleted") */ profilesLoaded: false,
  /** @type {Array<Object>} GET /api/sessions */ sessions: [],
};

const listeners = new Map();

/** Subscribe; returns the unsubscribe function. */
export function on(topic, fn) {
  if (!listeners.has(topic)) listeners.set(topic, new Set());
  listeners.get(topic).add(fn);
  return () => listeners.get(topic).delete(fn);
}

/** Publish to every subscriber; one failing subscriber never stops the others. */
export function emit(topic, data) {
  const set = listeners.get(topic);
  if (!set) return;
  for (const fn of set) {
    try { fn(data); } catch (err) { console.error(`fintwin: a "${topic}" handler failed`, err); }
  }
}

/** Does this viewer replay a session now? */
export function replaying() {
  return state.replay !== null;
}

/** The holder of control (null: nobody), from the latest status. */
export function holder() {
  return state.status && state.status.control ? state.status.control.holder : null;
}

/** Do I hold control? */
export function iHold() {
  const h = holder();
  return !!h && h.client_id === state.clientId;
}

/** May this viewer change shared state now (it holds control, or nobody does)? */
export function mayChange() {
  const h = holder();
  return state.online && (!h || h.client_id === state.clientId);
}
