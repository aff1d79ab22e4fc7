import { Microphone } from '../audio/microphone';
import type { Manifest } from '../core/manifest';
import { CaptureSession, type CaptureStatus } from './capture-session';
import type { InferenceClient } from './inference-client';

/** The microphone's delay and how it is made up (see CaptureStatus). */
export type MicStatus = CaptureStatus;

/**
 * Live microphone -> face. The delay starts at what the first step needs (its look-ahead plus
 * capture buffering plus compute) and follows the machine, so the face stays as close to the
 * voice as this machine allows without stutter.
 */
export class MicSession extends CaptureSession {
  private mic?: Microphone;

  /** `onAudio` sees every captured batch (model rate) before it goes to the worker, e.g. to keep it. */
  static async start(
    client: InferenceClient, manifest: Manifest, template: Float32Array, ddimSteps: number,
    onStatus?: (s: MicStatus) => void, onAudio?: (samples: Float32Array) => void,
  ): Promise<MicSession> {
    const session = new MicSession(client, manifest, template, ddimSteps, { onStatus, onAudio });
    await session.open(async (onSamples) => (session.mic = await Microphone.open(manifest.sample_rate, onSamples)));
    return session;
  }

  get deviceLabel(): string {
    return this.mic?.deviceLabel ?? '';
  }
}
