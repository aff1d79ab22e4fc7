import { FacePolicyError } from '../core/errors';
import { AudioCapture } from './capture';

/**
 * Live microphone input at the model's sample rate: getUserMedia, then the same capture as any
 * other stream (src/audio/capture.ts). The tracks are the microphone's own: stopped on stop().
 */
export class Microphone {
  private constructor(private readonly capture: AudioCapture) {}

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
    try {
      return new Microphone(await AudioCapture.fromStream(stream, sampleRate, onSamples, { stopTracks: true }));
    } catch (e) {
      throw new FacePolicyError('mic-failed', `The microphone could not be started: ${(e as Error).message.replace(/^The audio could not be captured: /, '')}`);
    }
  }

  get deviceLabel(): string {
    return this.capture.label === 'audio track' ? 'microphone' : this.capture.label;
  }

  get context(): AudioContext {
    return this.capture.context;
  }

  /** Seconds of audio the capture holds before the page sees it (worklet batch + input buffering). */
  get bufferSeconds(): number {
    return this.capture.bufferSeconds;
  }

  /** Clock time (seconds) of the audio context that captures. */
  get currentTime(): number {
    return this.capture.currentTime;
  }

  stop(): Promise<void> {
    return this.capture.stop();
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
