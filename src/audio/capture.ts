import { FacePolicyError } from '../core/errors';
import { StreamingResampler } from './resample';
import captureWorkletUrl from './worklets/capture.worklet.ts?worker&url';

/** Samples per batch the capture worklet posts (about 20 ms; see capture.worklet.ts). */
export function captureBatchSamples(rate: number): number {
  return Math.max(128, Math.round((rate * 0.02) / 128) * 128);
}

export interface CaptureOptions {
  /** Also play what is captured to the speakers (default false: the page plays its own audio). */
  monitor?: boolean;
  /** Stop the stream's tracks when the capture stops (the microphone's own stream; not a page's). */
  stopTracks?: boolean;
  /** Called once if the captured track ends by itself (a call hung up, a device unplugged). */
  onEnded?: () => void;
}

/**
 * Live mono samples at the model's rate from a MediaStream (a microphone, a WebRTC track) or from
 * an AudioNode of the page's own graph, through the capture AudioWorklet. Nothing reaches the
 * speakers unless `monitor` is set. For a stream the AudioContext is made here at the model's
 * rate, so the browser resamples for us (we resample where a browser refuses that); an AudioNode
 * is tapped in its own context, at that context's rate, and resampled here.
 */
export class AudioCapture {
  private stopped = false;

  private constructor(
    readonly context: AudioContext,
    private readonly node: AudioWorkletNode,
    private readonly source: AudioNode,
    /** The context was made here (closed on stop); a page's own context is left running. */
    private readonly ownsContext: boolean,
    private readonly release: () => void,
    readonly label: string,
    private readonly monitored: boolean,
  ) {}

  /**
   * Seconds the capture holds audio before the page sees it: the worklet's batch and the
   * context's input buffering, at the context's rate.
   */
  get bufferSeconds(): number {
    return captureBatchSamples(this.context.sampleRate) / this.context.sampleRate + (this.context.baseLatency || 0);
  }

  static async fromStream(stream: MediaStream, sampleRate: number, onSamples: (s: Float32Array) => void, opts: CaptureOptions = {}): Promise<AudioCapture> {
    const track = stream.getAudioTracks()[0];
    const onEnded = () => opts.onEnded?.();
    track?.addEventListener('ended', onEnded);
    const stopTracks = () => { if (opts.stopTracks) stream.getTracks().forEach((t) => t.stop()); };
    let context: AudioContext | undefined;
    try {
      let source: MediaStreamAudioSourceNode;
      let resampler: StreamingResampler | undefined;
      try {
        context = new AudioContext({ sampleRate, latencyHint: 'interactive' });
        source = context.createMediaStreamSource(stream);
      } catch {
        void context?.close();
        context = new AudioContext({ latencyHint: 'interactive' });
        source = context.createMediaStreamSource(stream);
        resampler = new StreamingResampler(context.sampleRate, sampleRate);
      }
      const ctx = context;
      const node = await AudioCapture.tap(ctx, source, resampler, onSamples, opts.monitor);
      await ctx.resume();
      return new AudioCapture(ctx, node, source, true, () => {
        track?.removeEventListener('ended', onEnded);
        stopTracks();
      }, track?.label || 'audio track', !!opts.monitor);
    } catch (e) {
      track?.removeEventListener('ended', onEnded);
      stopTracks();
      void context?.close().catch(() => {});
      throw e instanceof FacePolicyError ? e : new FacePolicyError('audio-unsupported', `The audio could not be captured: ${(e as Error).message}`);
    }
  }

  /** Taps `node` in its own AudioContext (which must be a real-time one: an offline one never plays). */
  static async fromNode(node: AudioNode, sampleRate: number, onSamples: (s: Float32Array) => void, opts: CaptureOptions = {}): Promise<AudioCapture> {
    const ctx = node.context as AudioContext;
    const resampler = ctx.sampleRate === sampleRate ? undefined : new StreamingResampler(ctx.sampleRate, sampleRate);
    try {
      const tap = await AudioCapture.tap(ctx, node, resampler, onSamples, opts.monitor);
      return new AudioCapture(ctx, tap, node, false, () => {}, node.constructor.name, !!opts.monitor);
    } catch (e) {
      throw e instanceof FacePolicyError ? e : new FacePolicyError('audio-unsupported', `The AudioNode could not be captured: ${(e as Error).message}`);
    }
  }

  private static async tap(ctx: AudioContext, source: AudioNode, resampler: StreamingResampler | undefined, onSamples: (s: Float32Array) => void, monitor = false): Promise<AudioWorkletNode> {
    await ctx.audioWorklet.addModule(captureWorkletUrl);
    const node = new AudioWorkletNode(ctx, 'facepolicy-capture', { numberOfInputs: 1, numberOfOutputs: 0 });
    node.port.onmessage = (e: MessageEvent<Float32Array>) => onSamples(resampler ? resampler.push(e.data) : e.data);
    source.connect(node);
    if (monitor) source.connect(ctx.destination);
    return node;
  }

  /** Clock time (seconds) of the audio context that captures. */
  get currentTime(): number {
    return this.context.currentTime;
  }

  /** Stops delivering samples and lets go of what was made here (never of the page's own nodes). */
  async stop(): Promise<void> {
    if (this.stopped) return;
    this.stopped = true;
    this.node.port.onmessage = null;
    this.node.port.postMessage('stop');
    try { this.source.disconnect(this.node); } catch { /* already disconnected */ }
    // Only our own connections: a page's node may be connected elsewhere by the page.
    if (this.monitored) try { this.source.disconnect(this.context.destination); } catch { /* already disconnected */ }
    this.release();
    if (this.ownsContext) await this.context.close().catch(() => {});
  }
}
