// @ts-check
/* A bounded time series for the plots: a fixed-size circular buffer of rows of numbers,
   x (seconds) kept ascending. Pushing is O(1) and allocates nothing, so a state handler that
   feeds it stays cheap; ``columns()`` (at redraw time) builds the arrays uPlot draws.

   Time that steps back by more than NEW_RUN_S is a new run (or a replay seek back, or the
   history re-fed after a reconnect): the buffer starts again. A smaller step back is clock
   jitter (the runtime's state time extrapolates wall time between frames and can step back
   by tens of ms when a frame arrives): that row is kept at the last x, so x stays ascending. */

export const NEW_RUN_S = 1.0;

export class PlotBuffer {
  /** @param {number} capacity rows kept @param {number} width values per row (after x) */
  constructor(capacity, width) {
    this.capacity = capacity;
    this.width = width;
    this.x = new Float64Array(capacity);
    /** @type {Float64Array[]} NaN: no value */
    this.y = Array.from({ length: width }, () => new Float64Array(capacity));
    this.head = 0;  // next write
    this.length = 0;
  }

  clear() { this.head = 0; this.length = 0; }

  /** The newest x (NaN when empty). */
  last() {
    return this.length ? this.x[(this.head - 1 + this.capacity) % this.capacity] : NaN;
  }

  /** @param {number} x seconds @param {(number | null | undefined)[]} values */
  push(x, values) {
    if (!Number.isFinite(x)) return;
    const last = this.last();
    if (this.length && x < last - NEW_RUN_S) this.clear();
    else if (this.length && x < last) x = last;
    const i = this.head;
    this.x[i] = x;
    for (let k = 0; k < this.width; k++) {
      const v = values[k];
      this.y[k][i] = typeof v === "number" && Number.isFinite(v) ? v : NaN;
    }
    this.head = (i + 1) % this.capacity;
    if (this.length < this.capacity) this.length++;
  }

  /** Oldest first, rows within ``windowS`` of the newest: [xs, ys_0, ys_1, ...]; null for
   * a missing value (uPlot leaves a gap).
   * @param {number} windowS @returns {[number[], ...(number | null)[][]]} */
  columns(windowS) {
    const n = this.length, cap = this.capacity, start = (this.head - n + cap) % cap;
    const from = this.last() - windowS;
    /** @type {number[]} */
    const xs = [];
    /** @type {(number | null)[][]} */
    const ys = this.y.map(() => []);
    for (let j = 0; j < n; j++) {
      const i = (start + j) % cap;
      if (this.x[i] < from) continue;
      xs.push(this.x[i]);
      for (let k = 0; k < this.width; k++) {
        const v = this.y[k][i];
        ys[k].push(Number.isNaN(v) ? null : v);
      }
    }
    return [xs, ...ys];
  }
}
