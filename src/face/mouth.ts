/**
 * Mouth opening from the lip region of the manifest: the gap between the mean height of the upper
 * and of the lower lip vertices, relative to the rest pose. Works for any template whose lip mask
 * and "up" axis (+y, glTF's convention) are known; no vertex numbers are hard-coded.
 */
export class MouthMeter {
  private readonly upper: Int32Array;
  private readonly lower: Int32Array;
  private readonly rest: number;

  constructor(restPositions: Float32Array, lip: number[]) {
    const ys = lip.map((i) => restPositions[i * 3 + 1]);
    // Halfway between the highest and lowest lip vertex separates the upper and lower lip.
    const mid = (Math.min(...ys) + Math.max(...ys)) / 2;
    this.upper = Int32Array.from(lip.filter((i) => restPositions[i * 3 + 1] > mid));
    this.lower = Int32Array.from(lip.filter((i) => restPositions[i * 3 + 1] <= mid));
    this.rest = this.gap(restPositions);
  }

  private gap(v: ArrayLike<number>): number {
    let u = 0, l = 0;
    for (const i of this.upper) u += v[i * 3 + 1];
    for (const i of this.lower) l += v[i * 3 + 1];
    return u / Math.max(1, this.upper.length) - l / Math.max(1, this.lower.length);
  }

  /** Opening beyond the rest pose, in the template's units. */
  opening(v: ArrayLike<number>): number {
    return this.gap(v) - this.rest;
  }
}
