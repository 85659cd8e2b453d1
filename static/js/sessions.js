// Sessions: record, list, replay (filled in by the sessions feature).
export class Sessions {
  onStatus() {}
  onEvent() {}
  load() { document.getElementById("sessions-panel").hidden = true; }
}
