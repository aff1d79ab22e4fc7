import type { Manifest } from '../core/manifest';
import { FrameTimeline } from '../face/timeline';
import type { FramesEvent, InferenceClient } from './inference-client';

export interface CaptureStatus {
  /**
   * Seconds from capturing a sound to showing the face for it: the delay the page would put on
   * its own playback of the same audio. The sum of `lookahead`, `captureBuffer` and the model's
   * compute time on this machine.
   */
  latency: number;
  /** Seconds of captured audio the model has not processed yet. */
  backlog: number;
  /** The model's look-ahead (seconds of audio a frame needs after its own time). */
  lookahead: number;
  /** Seconds the capture holds audio before the page gets it (worklet batch + input buffering). */
  captureBuffer: number;
}

/** What a capture gives this session: its samples go to `onSamples`; it stops on `stop()`. */
export interface OpenCapture {
  readonly bufferSeconds: number;
  stop(): Promise<void>;
}

export interface CaptureSessionOptions {
  onStatus?: (s: CaptureStatus) => void;
  /** Sees every captured batch (model rate) before it goes to the worker, e.g. to keep it. */
  onAudio?: (samples: Float32Array) => void;
}

/** Margin over the measured need, for the jitter of steps and of the page's timers. */
const JITTER_S = 0.06;

/**
 * Live captured audio -> face: the microphone (MicSession) and an attached track or AudioNode
 * (AttachSession). Frames are shown on the page's clock, a delay after their audio was captured.
 * The delay starts at what the first step needs (look-ahead + capture buffering + compute) and
 * follows the machine: a late step raises it at once, early ones lower it slowly, so the face stays
 * as close to the voice as this machine allows without stutter, and recovers after a slow spell.
 * An interrupt (`restart`) drops the worker stream of what was said so far (its late frames carry
 * the old stream id and are dropped by the player) and starts a new one from the neutral face
 * with the next captured sample, while the capture keeps running.
 */
export class CaptureSession {
  timeline: FrameTimeline;
  streamId: number;
  protected capture?: OpenCapture;
  private captureStart = -1; // page clock (s) at which sample 0 of the current stream was captured
  private captured = 0;
  private processed = 0;
  private delay: number;
  private stopped = false;
  private readonly lookahead: number;

  protected constructor(
    private readonly client: InferenceClient,
    private readonly manifest: Manifest,
    private readonly template: Float32Array,
    private readonly ddimSteps: number,
    private readonly opts: CaptureSessionOptions,
  ) {
    this.timeline = new FrameTimeline(manifest.fps, template.length, Infinity, template);
    this.streamId = client.start(ddimSteps);
    this.lookahead = manifest.windows.lookahead_samples / manifest.sample_rate;
    this.delay = -1;
  }

  /** Starts the capture; on failure the worker stream is closed again. */
  protected async open(start: (onSamples: (s: Float32Array) => void) => Promise<OpenCapture>): Promise<void> {
    try {
      this.capture = await start((samples) => this.onSamples(samples));
    } catch (e) {
      this.client.stop(this.streamId);
      throw e;
    }
  }

  get captureBuffer(): number {
    return this.capture?.bufferSeconds ?? 0;
  }

  /**
   * Seconds between a sound being captured and the face for it on screen (its current value; a
   * status event reports each change). Before the first step: the estimate it starts from.
   */
  get latency(): number {
    return this.delay >= 0 ? this.delay : this.lookahead + this.captureBuffer;
  }

  private onSamples(samples: Float32Array): void {
    if (this.stopped) return;
    const now = performance.now() / 1000;
    this.captured += samples.length;
    // The batch just delivered ends now; its first sample was captured a batch earlier.
    if (this.captureStart < 0) {
      this.captureStart = now - samples.length / this.manifest.sample_rate;
      if (this.delay >= 0) this.timeline.startTime = this.captureStart + this.delay;
    }
    this.opts.onAudio?.(samples);
    this.client.pushAudio(this.streamId, samples);
  }

  onFrames(e: FramesEvent): void {
    this.timeline.push(e.first, e.vertices);
    this.processed = e.nextSamplesNeeded;
    const now = performance.now() / 1000;
    const fps = this.manifest.fps;
    // Frame `first` must not be due before it arrived (plus a margin for jitter): the smallest
    // workable delay. A late step raises the delay at once; an early one lowers it by at most
    // 20 ms per step, so that a slow start (device warm-up, first-run compile) is not kept
    // forever and the face never visibly jumps.
    const needed = now + JITTER_S - (this.captureStart + e.first / fps);
    this.delay = this.delay < 0 || needed > this.delay ? needed : Math.max(needed, this.delay - 0.02);
    this.timeline.startTime = this.captureStart + this.delay;
    this.opts.onStatus?.({
      latency: this.delay, backlog: Math.max(0, (this.captured - this.processed) / this.manifest.sample_rate),
      lookahead: this.lookahead, captureBuffer: this.captureBuffer,
    });
  }

  /**
   * Interrupt: the stream of what was said so far is stopped, and a new one from the neutral face
   * takes the next captured sample as its sample 0. The delay is kept (the machine is the same).
   */
  restart(): void {
    if (this.stopped) return;
    this.client.stop(this.streamId);
    this.streamId = this.client.start(this.ddimSteps);
    this.timeline = new FrameTimeline(this.manifest.fps, this.template.length, Infinity, this.template);
    this.captureStart = -1;
    this.captured = 0;
    this.processed = 0;
  }

  /** The face's clock: the page's, in seconds. */
  clock(): number {
    return performance.now() / 1000;
  }

  sample(): Float32Array {
    return this.timeline.sample(this.clock());
  }

  async stop(): Promise<void> {
    if (this.stopped) return;
    this.stopped = true;
    this.client.stop(this.streamId);
    await this.capture?.stop();
  }
}
