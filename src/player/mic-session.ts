import { Microphone } from '../audio/microphone';
import type { Manifest } from '../core/manifest';
import { FrameTimeline } from '../face/timeline';
import type { FramesEvent, InferenceClient } from './inference-client';

export interface MicStatus {
  /** Seconds from capturing a sound to showing the face for it. */
  latency: number;
  /** Seconds of captured audio the model has not processed yet. */
  backlog: number;
}

/**
 * Live microphone -> face. Frames are shown on the page's clock, a fixed delay after their audio
 * was captured. The delay starts at what the first step needs (its look-ahead plus compute) and
 * only grows when a step arrives late, so the face stays as close to the voice as this machine
 * allows without stutter.
 */
export class MicSession {
  readonly timeline: FrameTimeline;
  private mic?: Microphone;
  readonly streamId: number;
  private captureStart = -1; // page clock (s) at which sample 0 was captured
  private captured = 0;
  private processed = 0;
  private delay = -1;
  private stopped = false;

  private constructor(
    private readonly client: InferenceClient,
    private readonly manifest: Manifest,
    template: Float32Array,
    ddimSteps: number,
    private readonly onStatus?: (s: MicStatus) => void,
    private readonly onAudio?: (samples: Float32Array) => void,
  ) {
    this.timeline = new FrameTimeline(manifest.fps, template.length, Infinity, template);
    this.streamId = client.start(ddimSteps);
  }

  /** `onAudio` sees every captured batch (model rate) before it goes to the worker, e.g. to keep it. */
  static async start(
    client: InferenceClient, manifest: Manifest, template: Float32Array, ddimSteps: number,
    onStatus?: (s: MicStatus) => void, onAudio?: (samples: Float32Array) => void,
  ): Promise<MicSession> {
    const session = new MicSession(client, manifest, template, ddimSteps, onStatus, onAudio);
    try {
      session.mic = await Microphone.open(manifest.sample_rate, (samples) => session.onSamples(samples));
    } catch (e) {
      client.stop(session.streamId);
      throw e;
    }
    return session;
  }

  get deviceLabel(): string {
    return this.mic?.deviceLabel ?? '';
  }

  private onSamples(samples: Float32Array): void {
    if (this.stopped) return;
    const now = performance.now() / 1000;
    this.captured += samples.length;
    // The batch just delivered ends now; its first sample was captured a batch earlier.
    if (this.captureStart < 0) this.captureStart = now - samples.length / this.manifest.sample_rate;
    this.onAudio?.(samples);
    this.client.pushAudio(this.streamId, samples);
  }

  onFrames(e: FramesEvent): void {
    this.timeline.push(e.first, e.vertices);
    this.processed = e.nextSamplesNeeded;
    const now = performance.now() / 1000;
    const fps = this.manifest.fps;
    // Frame `first` must not be due before it arrived (plus a margin for jitter): the smallest
    // workable delay. A late step raises the delay at once; an early one lowers it by at most
    // 20 ms per step, so that a slow start (device warm-up, first-run compile) is not kept forever
    // and the face never visibly jumps.
    const needed = now + 0.06 - (this.captureStart + e.first / fps);
    this.delay = this.delay < 0 || needed > this.delay ? needed : Math.max(needed, this.delay - 0.02);
    this.timeline.startTime = this.captureStart + this.delay;
    this.onStatus?.({ latency: this.delay, backlog: Math.max(0, (this.captured - this.processed) / this.manifest.sample_rate) });
  }

  sample(): Float32Array {
    return this.timeline.sample(performance.now() / 1000);
  }

  async stop(): Promise<void> {
    if (this.stopped) return;
    this.stopped = true;
    this.client.stop(this.streamId);
    await this.mic?.stop();
  }
}
