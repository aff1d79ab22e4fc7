/** How long the face takes to settle to rest after an interrupt or the end of pushed audio. */
export const EASE_SECONDS = 0.12;

/**
 * The face easing from where it was to the template's rest pose, on the face's clock (seconds):
 * a smoothstep blend that is exactly the rest pose from `start + seconds` on, however late the
 * display draws it, so "at rest within 200 ms" holds on a busy machine too.
 */
export class RestEase {
  private readonly from: Float32Array;
  private readonly out: Float32Array;

  constructor(from: Float32Array, private readonly rest: Float32Array, readonly start: number, readonly seconds = EASE_SECONDS) {
    this.from = from.slice();
    this.out = new Float32Array(rest.length);
  }

  /** The vertices at clock time `t`, or undefined once the ease is over (the face is at rest). */
  sample(t: number): Float32Array | undefined {
    if (t >= this.start + this.seconds) return undefined;
    const x = (t - this.start) / this.seconds;
    const u = x <= 0 ? 0 : x * x * (3 - 2 * x); // share of the way to rest
    for (let k = 0; k < this.out.length; k++) this.out[k] = this.from[k] + u * (this.rest[k] - this.from[k]);
    return this.out;
  }
}
