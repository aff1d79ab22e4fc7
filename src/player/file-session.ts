import { mixToMono } from '../audio/decode';
import { StreamingResampler } from '../audio/resample';
import type { DecodedAudio } from '../audio/wav';
import { FacePolicyError } from '../core/errors';
import type { Manifest } from '../core/manifest';
import { StreamWindows } from '../core/windows';
import { FrameTimeline } from '../face/timeline';
import type { FramesEvent, InferenceClient } from './inference-client';

export interface FileSessionOptions {
  ddimSteps: number;
  /** Seconds of animation to have ready before the sound starts (and after a stall). */
  startBuffer?: number;
  /** Never run further ahead of playback than this (seconds): long files stream step by step. */
  maxLead?: number;
  onStatus?: (s: FileSessionStatus) => void;
  onEnded?: () => void;
}

export type FileSessionState = 'buffering' | 'playing' | 'ended' | 'stopped';

export interface FileSessionStatus {
  state: FileSessionState;
  /** Seconds of audio played so far. */
  time: number;
  duration: number;
  stalls: number;
  /** Seconds of audio handed to the model so far. */
  sent: number;
}

const PLAY_CHUNK_SECONDS = 2;

/**
 * Plays a decoded file in sync with the face. The sound is scheduled on an AudioContext running at
 * the file's own rate; frame n is shown at the context time at which sample n * rate / fps is
 * heard. Audio reaches the model in small pieces as playback proceeds, so a ten-minute file
 * costs the same per second as a short one. When the model falls behind, the AudioContext is
 * suspended (its clock stops, so sound and face stay together) until a buffer is rebuilt.
 */
export class FileSession {
  readonly context: AudioContext;
  readonly timeline: FrameTimeline;
  readonly duration: number;
  readonly streamId: number;
  private readonly mono: Float32Array;
  private readonly resampler: StreamingResampler;
  private readonly audioSamples: number; // input length at the model rate
  private readonly totalFrames: number;
  private readonly modelRate: number;
  private readonly stepSamples: number; // model-rate samples per policy step
  private endSent = false;
  private fedInput = 0; // samples of `mono` handed to the resampler
  private sentSamples = 0; // model-rate samples sent to the worker
  private nextSamplesNeeded: number;
  private scheduledUntil = 0; // file samples scheduled for playback
  private startTime = -1; // context time of file sample 0
  private state: FileSessionState = 'buffering';
  private rebuffer: number;
  private stalls = 0;
  private done = false;
  private sources: AudioBufferSourceNode[] = [];
  private timer: number;

  constructor(
    private readonly audio: DecodedAudio,
    private readonly client: InferenceClient,
    manifest: Manifest,
    template: Float32Array,
    private readonly opts: FileSessionOptions,
  ) {
    if (audio.sampleRate < 3000 || audio.sampleRate > 768000) {
      throw new FacePolicyError('audio-unsupported', `The file's sample rate, ${audio.sampleRate} Hz, is outside what browsers can play (3000 to 768000 Hz).`);
    }
    try {
      // At the file's own rate the sound needs no resampling before the output device.
      this.context = new AudioContext({ sampleRate: audio.sampleRate, latencyHint: 'playback' });
    } catch {
      this.context = new AudioContext({ latencyHint: 'playback' });
    }
    this.mono = mixToMono(audio.channels);
    this.duration = this.mono.length / audio.sampleRate;
    this.resampler = new StreamingResampler(audio.sampleRate, manifest.sample_rate);
    const windows = new StreamWindows(manifest);
    this.audioSamples = Math.round((this.mono.length * manifest.sample_rate) / audio.sampleRate);
    this.totalFrames = windows.frameCount(this.audioSamples);
    this.timeline = new FrameTimeline(manifest.fps, template.length, Infinity, template);
    this.rebuffer = opts.startBuffer ?? 0.6;
    this.modelRate = manifest.sample_rate;
    this.stepSamples = windows.stepSamples;
    // What the first step (c = 0) waits for; later steps report theirs.
    this.nextSamplesNeeded = windows.samplesNeeded(0);
    this.streamId = client.start(opts.ddimSteps);
    this.feed();
    // Feeding and scheduling run on a timer too, so they continue in a background tab.
    this.timer = setInterval(() => this.tick(), 100) as unknown as number;
  }

  /** Called by the owner for each frames message of this stream. */
  onFrames(e: FramesEvent): void {
    this.timeline.push(e.first, e.vertices);
    this.nextSamplesNeeded = e.nextSamplesNeeded;
    this.feed();
    this.tick();
  }

  onDone(): void {
    this.done = true;
    this.tick();
  }

  /** Context time now audible at the speakers (output latency taken into account). */
  audibleTime(): number {
    const ctx = this.context;
    const ts = ctx.getOutputTimestamp?.();
    if (ts && ts.contextTime !== undefined && ts.performanceTime !== undefined && ts.performanceTime > 0 && ctx.state === 'running') {
      return ts.contextTime + (performance.now() - ts.performanceTime) / 1000;
    }
    return ctx.currentTime - (ctx.outputLatency || 0);
  }

  /** Vertices to draw now. */
  sample(): Float32Array {
    return this.timeline.sample(this.startTime < 0 ? -Infinity : this.audibleTime());
  }

  /** Seconds of the file heard so far. */
  get playbackTime(): number {
    return this.startTime < 0 ? 0 : Math.max(0, Math.min(this.duration, this.audibleTime() - this.startTime));
  }

  private feed(): void {
    if (this.state === 'stopped' || this.endSent) return;
    // Far enough ahead of playback: send nothing (the worker idles); the timer feeds again later.
    // Sending even just what the next step waits for would let it run on without bound.
    if (this.startTime >= 0 && this.timeline.lead(this.audibleTime()) >= (this.opts.maxLead ?? 6)) return;
    // Otherwise keep the worker one step ahead of what it waits for.
    const target = Math.min(this.audioSamples, this.nextSamplesNeeded + this.stepSamples);
    const chunk = Math.ceil((this.stepSamples * this.audio.sampleRate) / this.modelRate);
    while (this.sentSamples < target && this.fedInput < this.mono.length) {
      const n = Math.min(this.mono.length - this.fedInput, chunk);
      this.send(this.resampler.push(this.mono.subarray(this.fedInput, this.fedInput + n)));
      this.fedInput += n;
    }
    if (this.fedInput >= this.mono.length) {
      this.send(this.resampler.flush());
      this.endSent = true;
      this.client.end(this.streamId);
    }
  }

  private send(samples: Float32Array): void {
    if (samples.length === 0) return;
    this.sentSamples += samples.length;
    this.client.pushAudio(this.streamId, samples);
  }

  private tick(): void {
    if (this.state === 'stopped' || this.state === 'ended') return;
    const tl = this.timeline;
    const complete = this.done || tl.frameCount >= this.totalFrames;
    if (this.state === 'buffering') {
      const ahead = (tl.frameCount - 1) / tl.fps - Math.max(0, this.playbackTime);
      if (complete || ahead >= this.rebuffer) void this.play();
    } else if (this.state === 'playing') {
      const t = this.audibleTime();
      if (t - this.startTime >= this.duration) {
        this.finish();
        return;
      }
      if (!complete && tl.lead(this.context.currentTime) < 0.05) {
        // The model fell behind: stop the clock until there is a buffer again (and a bigger one).
        this.state = 'buffering';
        this.stalls++;
        this.rebuffer = Math.min(this.rebuffer * 2, 8);
        void this.context.suspend();
      }
      this.schedule();
    }
    this.feed();
    this.opts.onStatus?.({ state: this.state, time: this.playbackTime, duration: this.duration, stalls: this.stalls, sent: this.sentSamples / this.modelRate });
  }

  private async play(): Promise<void> {
    if (this.startTime < 0) {
      this.state = 'playing';
      await this.context.resume();
      this.startTime = this.context.currentTime + 0.1;
      this.timeline.startTime = this.startTime;
      this.schedule();
    } else {
      this.state = 'playing';
      await this.context.resume();
    }
  }

  /** Schedules sound a few seconds ahead of the clock, in chunks (no giant AudioBuffer). */
  private schedule(): void {
    const ctx = this.context;
    const rate = this.audio.sampleRate;
    const horizon = (ctx.currentTime - this.startTime + 2 * PLAY_CHUNK_SECONDS) * rate;
    while (this.scheduledUntil < this.mono.length && this.scheduledUntil < horizon) {
      const from = this.scheduledUntil;
      const n = Math.min(this.mono.length - from, PLAY_CHUNK_SECONDS * rate);
      const buffer = ctx.createBuffer(this.audio.channels.length, n, rate);
      this.audio.channels.forEach((ch, c) => buffer.copyToChannel(ch.subarray(from, from + n) as Float32Array<ArrayBuffer>, c));
      const src = ctx.createBufferSource();
      src.buffer = buffer;
      src.connect(ctx.destination);
      src.start(this.startTime + from / rate);
      src.onended = () => { this.sources = this.sources.filter((s) => s !== src); };
      this.sources.push(src);
      this.scheduledUntil = from + n;
    }
  }

  private finish(): void {
    this.state = 'ended';
    clearInterval(this.timer);
    this.opts.onStatus?.({ state: this.state, time: this.duration, duration: this.duration, stalls: this.stalls, sent: this.sentSamples / this.modelRate });
    this.opts.onEnded?.();
    void this.context.close();
  }

  stop(): void {
    if (this.state === 'stopped' || this.state === 'ended') return;
    this.state = 'stopped';
    clearInterval(this.timer);
    this.client.stop(this.streamId);
    for (const s of this.sources) { try { s.stop(); } catch { /* not started */ } }
    void this.context.close();
  }
}
