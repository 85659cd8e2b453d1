// @ts-check
// Full-resolution history in columns (Float64Array rings): every sample stays available while
// the charts are paused; only drawing decimates. A gap is a row of its own (the charts draw a
// null there), so a line never crosses missing data.

export class Ring {
  /**
   * @param {string[]} columns - the value columns (robot time is column "t", kept apart)
   * @param {number} capacity - rows kept (the oldest are dropped)
   */
  constructor(columns, capacity) {
    this.columns = columns;
    this.index = Object.fromEntries(columns.map((c, i) => [c, i]));
    this.capacity = capacity;
    this.t = new Float64Array(capacity);
    this.gap = new Uint8Array(capacity);
    this.cols = columns.map(() => new Float64Array(capacity));
    this.clear();
  }

  clear() {
    /** @type {number} */ this.start = 0;          // the oldest row's slot
    /** @type {number} */ this.length = 0;
    /** @type {number} */ this.lastT = -Infinity;  // robot time of the newest data row
    /** @type {number} */ this.version = (this.version || 0) + 1;
  }

  /** Rows are kept in robot-time order: a row older than the newest starts afresh (the robot
   * restarted, a replay began or seeked back). A row too far after the newest follows a gap. */
  push(t, values, gapS) {
    if (t < this.lastT - 1e-9) this.clear();
    else if (this.length && !this.lastIsGap() && t - this.lastT > gapS) this._row((this.lastT + t) / 2, null);
    this._row(t, values);
    this.lastT = t;
  }

  /** The data breaks here (a link drop, a reconnect, a replay's jump): a gap row at once, so
   * the chart shows the break even if no data ever follows. */
  markGap() {
    if (this.length && !this.lastIsGap()) this._row(this.lastT + 1e-6, null);
  }

  lastIsGap() {
    return this.length > 0 && this.gap[this.slot(this.length - 1)] === 1;
  }

  _row(t, values) {
    let slot;
    if (this.length < this.capacity) {
      slot = (this.start + this.length) % this.capacity;
      this.length++;
    } else {
      slot = this.start;
      this.start = (this.start + 1) % this.capacity;
    }
    this.t[slot] = t;
    this.gap[slot] = values === null ? 1 : 0;
    for (let c = 0; c < this.cols.length; c++) this.cols[c][slot] = values === null ? NaN : values[c];
    this.version++;
  }

  slot(i) { return (this.start + i) % this.capacity; }

  /** The first row index (0 = oldest) with t >= t0 (binary search: rows are in time order). */
  lowerBound(t0) {
    let lo = 0, hi = this.length;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (this.t[this.slot(mid)] < t0) lo = mid + 1; else hi = mid;
    }
    return lo;
  }

  /** Robot time of the oldest row (NaN when empty). */
  firstT() { return this.length ? this.t[this.start] : NaN; }

  /**
   * The rows in [t0, t1] decimated for drawing: per bucket of `bucketS` robot seconds the
   * minimum and the maximum of each series (in time order), so peaks survive; a gap row
   * becomes a null in every series. `series` are functions (slot) => value, NaN for none.
   * @returns {{x: number[], ys: Array<Array<number|null>>}}
   */
  decimate(t0, t1, bucketS, series) {
    const n = series.length;
    const x = [], ys = series.map(() => []);
    const from = Math.max(0, this.lowerBound(t0) - 1);
    if (bucketS <= 0 || !this.length) return { x, ys };
    // each bucket: first, min, max and their times, per series; flushed when the bucket ends
    let bucket = NaN;
    const lo = new Float64Array(n), hi = new Float64Array(n), tLo = new Float64Array(n), tHi = new Float64Array(n);
    const any = new Uint8Array(n);
    let bucketT = 0;
    const flush = () => {
      if (Number.isNaN(bucket)) return;
      // two points per bucket: at the min's and the max's times (the earlier first); a series
      // without a value in this bucket draws null at both
      const t1_ = bucketT, t2_ = bucketT + bucketS / 2;
      x.push(t1_, t2_);
      for (let k = 0; k < n; k++) {
        if (!any[k]) { ys[k].push(null, null); continue; }
        if (tLo[k] <= tHi[k]) ys[k].push(lo[k], hi[k]); else ys[k].push(hi[k], lo[k]);
      }
      bucket = NaN;
    };
    for (let i = from; i < this.length; i++) {
      const s = this.slot(i);
      const t = this.t[s];
      if (t > t1) {
        // one row past the end keeps the line running to the edge
        if (!this.gap[s] && i > from) { flush(); x.push(t); for (let k = 0; k < n; k++) ys[k].push(num(series[k](s))); }
        break;
      }
      if (this.gap[s]) {
        flush();
        x.push(t);
        for (let k = 0; k < n; k++) ys[k].push(null);
        continue;
      }
      if (bucketS <= 0.0101) {            // full resolution: every row as it is
        x.push(t);
        for (let k = 0; k < n; k++) ys[k].push(num(series[k](s)));
        continue;
      }
      const b = Math.floor(t / bucketS);
      if (b !== bucket) {
        flush();
        bucket = b;
        bucketT = t;
        any.fill(0);
      }
      for (let k = 0; k < n; k++) {
        const v = series[k](s);
        if (Number.isNaN(v)) continue;
        if (!any[k]) { lo[k] = hi[k] = v; tLo[k] = tHi[k] = t; any[k] = 1; continue; }
        if (v < lo[k]) { lo[k] = v; tLo[k] = t; }
        if (v > hi[k]) { hi[k] = v; tHi[k] = t; }
      }
    }
    flush();
    return { x, ys };
  }
}

function num(v) {
  return Number.isNaN(v) ? null : v;
}
