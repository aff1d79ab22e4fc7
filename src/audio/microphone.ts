import { FacePolicyError } from '../core/errors';
import { StreamingResampler } from './resample';
import captureWorkletUrl from './worklets/capture.worklet.ts?worker&url';

/**
 * Live microphone input at the model's sample rate. The AudioContext is created at that rate so
 * the browser resamples the device for us; where a browser refuses to connect a device to a
 * context of another rate, we capture at the device rate and resample ourselves.
 */
export class Microphone {
  private constructor(
    private readonly stream: MediaStream,
    readonly context: AudioContext,
    private readonly node: AudioWorkletNode,
    private readonly source: MediaStreamAudioSourceNode,
    readonly deviceLabel: string,
  ) {}

  /** Asks for the microphone and starts delivering mono samples at `sampleRate` to `onSamples`. */
  static async open(sampleRate: number, onSamples: (samples: Float32Array) => void): Promise<Microphone> {
    if (!navigator.mediaDevices?.getUserMedia) {
      throw new FacePolicyError('mic-failed',
        'This page cannot use a microphone: browsers allow it only on https:// pages or on localhost.');
    }
    let stream: MediaStream;
    try {
      stream = await navigator.mediaDevices.getUserMedia({
        audio: { channelCount: 1, echoCancellation: false, noiseSuppression: false, autoGainControl: true },
      });
    } catch (e) {
      throw micError(e);
    }
    const track = stream.getAudioTracks()[0];
    try {
      let context: AudioContext;
      let source: MediaStreamAudioSourceNode;
      let resampler: StreamingResampler | undefined;
      try {
        context = new AudioContext({ sampleRate, latencyHint: 'interactive' });
        source = context.createMediaStreamSource(stream);
      } catch {
        context = new AudioContext({ latencyHint: 'interactive' });
        source = context.createMediaStreamSource(stream);
        resampler = new StreamingResampler(context.sampleRate, sampleRate);
      }
      await context.audioWorklet.addModule(captureWorkletUrl);
      const node = new AudioWorkletNode(context, 'facepolicy-capture', { numberOfInputs: 1, numberOfOutputs: 0 });
      node.port.onmessage = (e: MessageEvent<Float32Array>) => {
        onSamples(resampler ? resampler.push(e.data) : e.data);
      };
      source.connect(node);
      await context.resume();
      return new Microphone(stream, context, node, source, track?.label ?? 'microphone');
    } catch (e) {
      stream.getTracks().forEach((t) => t.stop());
      throw e instanceof FacePolicyError ? e : new FacePolicyError('mic-failed', `The microphone could not be started: ${(e as Error).message}`);
    }
  }

  /** Clock time (seconds) of the audio context that captures. */
  get currentTime(): number {
    return this.context.currentTime;
  }

  async stop(): Promise<void> {
    this.node.port.postMessage('stop');
    this.source.disconnect();
    this.stream.getTracks().forEach((t) => t.stop());
    await this.context.close();
  }
}

export function micError(e: unknown): FacePolicyError {
  const name = (e as DOMException)?.name;
  switch (name) {
    case 'NotAllowedError':
    case 'SecurityError':
      return new FacePolicyError('mic-permission',
        'Microphone access was denied. Allow the microphone for this site (the icon in the address bar) and press Start again.');
    case 'NotFoundError':
    case 'OverconstrainedError':
      return new FacePolicyError('mic-missing', 'No microphone was found. Connect one (or enable it in the system settings) and press Start again.');
    case 'NotReadableError':
    case 'AbortError':
      return new FacePolicyError('mic-failed', 'The microphone is present but could not be opened; another application may be using it.');
    default:
      return new FacePolicyError('mic-failed', `The microphone could not be opened: ${(e as Error)?.message ?? String(e)}`);
  }
}
