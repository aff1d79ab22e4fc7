/**
 * Band-limited resampling (windowed-sinc interpolation, Kaiser window), streaming.
 *
 * Why not the Web Audio API: Chromium's AudioBufferSourceNode resamples with linear interpolation
 * when rendered through an OfflineAudioContext at another rate, with no anti-aliasing filter. A
 * 10 kHz tone taken from 44.1 kHz to 16 kHz comes out as a 6 kHz alias at 85 % of its amplitude.
 * This resampler is the same in the page, the worker and Node, so tests cover what users run.
 *
 * Output sample j sits at input time j * fromRate / toRate and is sum_i x[i] h(t - i), where h is
 * a sinc low-pass at `rolloff` times the lower Nyquist frequency, windowed to `zeros` zero
 * crossings each side. Samples before the start and after the end count as zeros.
 */

const TABLE_RES = 512; // kernel table entries per zero crossing (linearly interpolated)

export interface ResamplerOptions {
  /** Zero crossings of the sinc on each side: filter length vs. transition-band width. */
  zeros?: number;
  /** Cut-off as a fraction of the lower Nyquist frequency. */
  rolloff?: number;
  /** Kaiser window shape (8 ≈ 80 dB stop-band). */
  kaiserBeta?: number;
}

export class StreamingResampler {
  readonly fromRate: number;
  readonly toRate: number;
  private readonly step: number; // input samples per output sample
  private readonly scale: number; // kernel frequency scale (2 fc in cycles per input sample)
  private readonly halfWidth: number; // in input samples
  private readonly table: Float32Array;
  private readonly zeros: number;
  /** Input kept for the kernel's reach; buffer[0] is input sample `bufferStart`. */
  private buffer = new Float32Array(0);
  private bufferStart = 0;
  private inputLength = 0;
  private nextOutput = 0;

  constructor(fromRate: number, toRate: number, opts: ResamplerOptions = {}) {
    if (!(fromRate > 0) || !(toRate > 0)) throw new RangeError(`resample: invalid sample rates ${fromRate} -> ${toRate}`);
    this.fromRate = fromRate;
    this.toRate = toRate;
    this.zeros = opts.zeros ?? 16;
    const rolloff = opts.rolloff ?? 0.95;
    this.step = fromRate / toRate;
    this.scale = Math.min(1, toRate / fromRate) * rolloff;
    this.halfWidth = this.zeros / this.scale;
    this.table = kernelTable(this.zeros, opts.kaiserBeta ?? 8);
  }

  /** Appends input and returns every output sample that no longer depends on future input. */
  push(input: Float32Array): Float32Array {
    this.append(input);
    const lastReady = Math.floor((this.inputLength - 1 - this.halfWidth) / this.step);
    return this.produce(lastReady + 1);
  }

  /** Ends the stream: returns the remaining output, round(inputLength * toRate / fromRate) in all. */
  flush(): Float32Array {
    return this.produce(Math.round((this.inputLength * this.toRate) / this.fromRate));
  }

  private append(input: Float32Array): void {
    // Drop what no future output can reach.
    const keepFrom = Math.max(0, Math.floor(this.nextOutput * this.step - this.halfWidth) - 1);
    const drop = Math.min(Math.max(0, keepFrom - this.bufferStart), this.buffer.length);
    const kept = this.buffer.subarray(drop);
    const next = new Float32Array(kept.length + input.length);
    next.set(kept);
    next.set(input, kept.length);
    this.buffer = next;
    this.bufferStart += drop;
    this.inputLength += input.length;
  }

  private produce(until: number): Float32Array {
    const count = Math.max(0, until - this.nextOutput);
    const out = new Float32Array(count);
    const { step, scale, halfWidth, table, buffer, bufferStart } = this;
    const limit = this.zeros * TABLE_RES;
    for (let k = 0; k < count; k++) {
      const t = (this.nextOutput + k) * step;
      const lo = Math.max(Math.ceil(t - halfWidth), bufferStart);
      const hi = Math.min(Math.floor(t + halfWidth), bufferStart + buffer.length - 1);
      let acc = 0;
      for (let i = lo; i <= hi; i++) {
        const pos = Math.abs(t - i) * scale * TABLE_RES;
        if (pos >= limit) continue;
        const p = Math.floor(pos);
        const frac = pos - p;
        acc += buffer[i - bufferStart] * (table[p] + frac * (table[p + 1] - table[p]));
      }
      out[k] = acc * scale;
    }
    this.nextOutput += count;
    return out;
  }
}

/** sinc(x) * kaiser(x / zeros) for x in [0, zeros], TABLE_RES entries per unit (plus a guard). */
function kernelTable(zeros: number, beta: number): Float32Array {
  const n = zeros * TABLE_RES;
  const table = new Float32Array(n + 2);
  const i0b = besselI0(beta);
  for (let k = 0; k <= n; k++) {
    const x = k / TABLE_RES;
    const sinc = x === 0 ? 1 : Math.sin(Math.PI * x) / (Math.PI * x);
    const r = x / zeros;
    table[k] = sinc * (besselI0(beta * Math.sqrt(Math.max(0, 1 - r * r))) / i0b);
  }
  return table;
}

function besselI0(x: number): number {
  // Power series; converges fast for the small arguments a Kaiser window uses.
  let sum = 1, term = 1;
  for (let k = 1; k < 50; k++) {
    term *= (x / (2 * k)) ** 2;
    sum += term;
    if (term < sum * 1e-17) break;
  }
  return sum;
}

/** Whole-buffer convenience: the same filter as streaming. */
export function resample(samples: Float32Array, fromRate: number, toRate: number, opts?: ResamplerOptions): Float32Array {
  if (fromRate === toRate) return samples;
  const r = new StreamingResampler(fromRate, toRate, opts);
  const head = r.push(samples);
  const tail = r.flush();
  const out = new Float32Array(head.length + tail.length);
  out.set(head);
  out.set(tail, head.length);
  return out;
}
