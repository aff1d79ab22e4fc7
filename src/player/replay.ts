import { FacePolicyError } from '../core/errors';
import type { AnimationRecord } from './animation-record';

/**
 * Plays a recorded animation again with its sound — the model is not run again — so it can be
 * recorded as a video. Frame k is shown when sample k * rate / fps is heard, as in playback.
 */
export class ReplaySession {
  readonly context: AudioContext;
  /** All of the replay's sound passes through this node (speakers and recorders tap it). */
  readonly output: GainNode;
  /** Seconds of sound. */
  readonly duration: number;
  /** Not a model stream: frames messages never match it. */
  readonly streamId = -1;
  /** Audio-context time of frame 0 (once started). */
  startTime = -1;
  private readonly out: Float32Array;
  private source?: AudioBufferSourceNode;
  private endedResolve!: () => void;
  readonly ended = new Promise<void>((resolve) => { this.endedResolve = resolve; });

  constructor(private readonly record: AnimationRecord) {
    const audio = record.audio;
    if (!audio) {
      throw new FacePolicyError('recording-unsupported',
        'Only a played file can be recorded as a video: the microphone\'s sound is not kept. Play a file, then record it.');
    }
    this.context = new AudioContext({ latencyHint: 'playback' });
    this.output = this.context.createGain();
    this.output.connect(this.context.destination);
    this.duration = audio.channels[0].length / audio.sampleRate;
    this.out = new Float32Array(record.frame(0).length);
  }

  /** Starts the sound shortly after now; returns the context time at which it starts. */
  async start(lead = 0.2): Promise<number> {
    const ctx = this.context;
    await ctx.resume();
    const audio = this.record.audio!;
    const buffer = ctx.createBuffer(audio.channels.length, audio.channels[0].length, audio.sampleRate);
    audio.channels.forEach((ch, c) => buffer.copyToChannel(ch as Float32Array<ArrayBuffer>, c));
    const src = ctx.createBufferSource();
    src.buffer = buffer;
    src.connect(this.output);
    src.onended = () => this.endedResolve();
    this.startTime = ctx.currentTime + lead;
    src.start(this.startTime);
    this.source = src;
    return this.startTime;
  }

  /** Seconds of the sound heard so far. */
  get playbackTime(): number {
    return this.startTime < 0 ? 0 : Math.max(0, Math.min(this.duration, this.context.currentTime - this.startTime));
  }

  /** Vertices due now, interpolated between the recorded frames. */
  sample(): Float32Array {
    const r = this.record;
    const pos = Math.min(Math.max(this.playbackTime * r.fps, 0), r.frameCount - 1);
    const i = Math.floor(pos), frac = pos - i;
    const a = r.frame(i), b = r.frame(Math.min(i + 1, r.frameCount - 1));
    for (let k = 0; k < this.out.length; k++) this.out[k] = a[k] + frac * (b[k] - a[k]);
    return this.out;
  }

  stop(): void {
    try { this.source?.stop(); } catch { /* not started */ }
    this.endedResolve();
    void this.context.close();
  }
}
