/**
 * Model frames on a clock. Frame n of a stream is shown at `startTime + n / fps` (seconds on the
 * AudioContext clock, so mouth and sound share one time base); between two frames the vertices are
 * interpolated linearly, which takes the model's frame rate to whatever the display runs at.
 */
export class FrameTimeline {
  private frames = new Map<number, Float32Array>();
  private lowest = 0;
  /** One past the highest frame index received. */
  private end = 0;
  private readonly out: Float32Array;

  constructor(
    readonly fps: number,
    readonly frameSize: number,
    /** Clock time of frame 0. */
    public startTime: number,
    initial: Float32Array,
  ) {
    this.out = new Float32Array(frameSize);
    this.frames.set(0, initial);
    this.end = 1;
  }

  /** Adds frames `first .. first + count - 1` from one flat buffer. */
  push(first: number, vertices: Float32Array): void {
    const count = vertices.length / this.frameSize;
    for (let k = 0; k < count; k++) {
      this.frames.set(first + k, vertices.subarray(k * this.frameSize, (k + 1) * this.frameSize));
    }
    this.end = Math.max(this.end, first + count);
  }

  /** Frames received so far (the highest index + 1). */
  get frameCount(): number {
    return this.end;
  }

  /** Seconds of animation available ahead of clock time `t` (negative: the face is behind). */
  lead(t: number): number {
    return this.startTime + (this.end - 1) / this.fps - t;
  }

  /** Fractional frame index at clock time `t`. */
  position(t: number): number {
    return (t - this.startTime) * this.fps;
  }

  /**
   * Vertices at clock time `t`: interpolated between the neighbouring frames, held at the last
   * frame when the model has not produced more yet. Frames older than the one shown are dropped,
   * so memory stays flat however long the stream runs.
   */
  sample(t: number): Float32Array {
    const pos = Math.min(Math.max(this.position(t), 0), this.end - 1);
    const i = Math.floor(pos);
    const frac = pos - i;
    const a = this.frames.get(i) ?? this.nearest(i);
    const b = frac > 0 ? this.frames.get(i + 1) ?? a : a;
    const out = this.out;
    for (let k = 0; k < out.length; k++) out[k] = a[k] + frac * (b[k] - a[k]);
    for (let n = this.lowest; n < i; n++) this.frames.delete(n);
    this.lowest = Math.max(this.lowest, i);
    return out;
  }

  private nearest(i: number): Float32Array {
    for (let n = i; n >= this.lowest; n--) {
      const f = this.frames.get(n);
      if (f) return f;
    }
    return this.frames.values().next().value!;
  }
}
