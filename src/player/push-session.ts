import { StreamingResampler } from '../audio/resample';
import { FacePolicyError } from '../core/errors';
import type { Manifest } from '../core/manifest';
import { FrameTimeline } from '../face/timeline';
import type { FramesEvent, InferenceClient } from './inference-client';

/** Compute the delay of pushed audio allows for beyond the look-ahead (FaceOptions.computeAllowance). */
export const DEFAULT_COMPUTE_ALLOWANCE_S = 0.25;

export interface PushStatus {
  /**
   * Seconds from the first chunk's arrival to the face showing its first sample: the delay the
   * page gives its own playback of the pushed audio (the model's look-ahead + a compute allowance).
   */
  latency: number;
  /** Seconds of the pushed audio the face is at (media time: sample n of the stream is n / rate s). */
  time: number;
  /** Seconds of audio pushed so far in this utterance. */
  received: number;
  /** Seconds pushed that the model has not animated yet. */
  backlog: number;
  /** The model's look-ahead, seconds. */
  lookahead: number;
  /** Frames that arrived after their time (this machine fell behind the stream). */
  lateFrames: number;
}

export interface PushSessionOptions {
  /** Seconds between the first chunk's arrival and the face showing that chunk's first sample. */
  latency: number;
  onStatus?: (s: PushStatus) => void;
  /** Sees every batch at the model rate before it goes to the worker, e.g. to keep it. */
  onAudio?: (samples: Float32Array) => void;
  /** end() was called, every frame has arrived and the last one is due: the utterance is over. */
  onFinished?: () => void;
}

/**
 * One utterance of PCM chunks pushed by the page (a voice agent's stream) -> face. The face's clock
 * is the pushed audio itself: frame n is sample n * rate / fps of the utterance, shown at
 * `latency + n / fps` seconds after the first chunk arrived, i.e. in sync with a page that starts
 * playing the utterance `latency` seconds after its first chunk. Chunks may come faster than real
 * time (they are buffered in the worker) or in any sizes; their rate is fixed per utterance.
 */
export class PushSession {
  readonly timeline: FrameTimeline;
  readonly streamId: number;
  readonly latency: number;
  private readonly modelRate: number;
  private readonly lookahead: number;
  private resampler?: StreamingResampler;
  private rate = 0;
  private startTime = -1; // page clock (s) of frame 0
  private received = 0; // input samples, at `rate`
  private processed = 0; // model-rate samples the worker has consumed
  private chunks = 0;
  private late = 0;
  private ended = false;
  private done = false;
  private finished = false;
  private stopped = false;
  private readonly timer: ReturnType<typeof setInterval>;

  constructor(private readonly client: InferenceClient, manifest: Manifest, template: Float32Array, ddimSteps: number, private readonly opts: PushSessionOptions) {
    this.timeline = new FrameTimeline(manifest.fps, template.length, Infinity, template);
    this.modelRate = manifest.sample_rate;
    this.lookahead = manifest.windows.lookahead_samples / manifest.sample_rate;
    this.latency = opts.latency;
    this.streamId = client.start(ddimSteps);
    // The end is noticed on a timer too, so it comes in a background tab (no animation frames).
    this.timer = setInterval(() => this.checkFinished(), 50);
  }

  /** end() has been called: later chunks belong to a new utterance. */
  get isEnded(): boolean {
    return this.ended;
  }

  /** Where the next chunk is named in errors. */
  get nextChunkName(): string {
    return `push() chunk ${this.chunks + 1}`;
  }

  /** Appends a checked chunk (float samples at `rate`; see src/audio/pcm.ts). */
  push(samples: Float32Array, rate: number, owned: boolean): void {
    const where = this.nextChunkName;
    if (this.ended || this.stopped) throw new FacePolicyError('audio-unsupported', `${where}: this utterance has ended; push() starts a new one.`);
    if (this.rate && rate !== this.rate) {
      throw new FacePolicyError('audio-unsupported',
        `${where} is at ${rate} Hz, the utterance so far at ${this.rate} Hz: the rate is fixed per utterance. Call end() (or interrupt()) before pushing audio at another rate, or resample it first.`);
    }
    this.chunks++;
    if (!this.rate) {
      this.rate = rate;
      if (rate !== this.modelRate) this.resampler = new StreamingResampler(rate, this.modelRate);
      this.startTime = performance.now() / 1000 + this.latency;
      this.timeline.startTime = this.startTime;
    }
    if (!samples.length) return;
    this.received += samples.length;
    // The worker takes the buffer over (transfer): never the page's own array.
    this.send(this.resampler ? this.resampler.push(samples) : owned ? samples : samples.slice());
  }

  private send(samples: Float32Array): void {
    if (!samples.length) return;
    this.opts.onAudio?.(samples);
    this.client.pushAudio(this.streamId, samples);
  }

  /** No more audio in this utterance: the model animates what it has, then `onFinished`. */
  end(): void {
    if (this.ended || this.stopped) return;
    this.ended = true;
    if (this.resampler) this.send(this.resampler.flush());
    this.client.end(this.streamId);
  }

  onFrames(e: FramesEvent): void {
    this.timeline.push(e.first, e.vertices);
    this.processed = e.nextSamplesNeeded;
    const now = this.clock();
    if (now > this.startTime + e.first / this.timeline.fps) this.late += e.vertices.length / this.timeline.frameSize;
    this.opts.onStatus?.({
      latency: this.latency, time: this.mediaTime, received: this.rate ? this.received / this.rate : 0,
      backlog: Math.max(0, (this.rate ? this.received / this.rate : 0) - this.processed / this.modelRate),
      lookahead: this.lookahead, lateFrames: this.late,
    });
    this.checkFinished();
  }

  onDone(): void {
    this.done = true;
    this.checkFinished();
  }

  private checkFinished(): void {
    if (this.finished || this.stopped || !this.ended || !this.done) return;
    if (this.startTime >= 0 && this.clock() < this.startTime + (this.timeline.frameCount - 1) / this.timeline.fps) return;
    this.finished = true;
    clearInterval(this.timer);
    this.opts.onFinished?.();
  }

  /** The face's clock: the page's, in seconds. */
  clock(): number {
    return performance.now() / 1000;
  }

  /** Seconds of the utterance the face is at. */
  get mediaTime(): number {
    return this.startTime < 0 ? 0 : Math.max(0, this.clock() - this.startTime);
  }

  sample(): Float32Array {
    return this.timeline.sample(this.clock());
  }

  stop(): void {
    if (this.stopped) return;
    this.stopped = true;
    clearInterval(this.timer);
    this.client.stop(this.streamId);
  }
}
