import { AudioCapture } from '../audio/capture';
import { FacePolicyError } from '../core/errors';
import type { Manifest } from '../core/manifest';
import { CaptureSession, type CaptureStatus } from './capture-session';
import type { InferenceClient } from './inference-client';

/** What `attach()` takes: audio the page already has. */
export type AttachSource = MediaStream | MediaStreamTrack | AudioNode;

export interface AttachOptions {
  /** Also play the source to the speakers (default false: the page plays its call audio itself). */
  monitor?: boolean;
}

/**
 * Checks a source before anything is opened, so that a wrong argument is a specific error and not
 * a DOMException from deep inside Web Audio.
 */
export function checkAttachSource(source: unknown): AttachSource {
  const where = 'attach()';
  if (typeof MediaStreamTrack !== 'undefined' && source instanceof MediaStreamTrack) {
    if (source.kind !== 'audio') throw new FacePolicyError('audio-unsupported', `${where} was given a ${source.kind} track; it needs an audio track (stream.getAudioTracks()[0]).`);
    if (source.readyState === 'ended') throw new FacePolicyError('audio-unsupported', `${where} was given an audio track that has ended ("${source.label}"): its call or device is gone. Attach a live track.`);
    return source;
  }
  if (typeof MediaStream !== 'undefined' && source instanceof MediaStream) {
    const tracks = source.getAudioTracks();
    if (!tracks.length) throw new FacePolicyError('audio-unsupported', `${where} was given a MediaStream without an audio track (${source.getVideoTracks().length} video track(s)). Attach a stream with audio, or its audio track.`);
    if (tracks.every((t) => t.readyState === 'ended')) throw new FacePolicyError('audio-unsupported', `${where} was given a MediaStream whose audio tracks have all ended. Attach a live stream.`);
    return source;
  }
  if (typeof AudioNode !== 'undefined' && source instanceof AudioNode) {
    const ctx = source.context;
    if (typeof OfflineAudioContext !== 'undefined' && ctx instanceof OfflineAudioContext) {
      throw new FacePolicyError('audio-unsupported', `${where} was given a node of an OfflineAudioContext, which never plays in real time. Use an AudioContext's node, or render the audio and push() it.`);
    }
    if (ctx.state === 'closed') throw new FacePolicyError('audio-unsupported', `${where} was given a node whose AudioContext is closed. Attach a node of a running context.`);
    if (source.numberOfOutputs === 0) throw new FacePolicyError('audio-unsupported', `${where} was given a ${source.constructor.name}, which has no output to listen to (e.g. the context's destination). Attach the node that feeds it.`);
    return source;
  }
  const what = source === null ? 'null' : typeof source === 'object' ? (source as object).constructor?.name ?? 'an object' : `a ${typeof source}`;
  throw new FacePolicyError('audio-unsupported', `${where} takes a MediaStream, a MediaStreamTrack or an AudioNode, not ${what}. For PCM samples use push(chunk, sampleRate).`);
}

/**
 * Audio the page already has -> face: a WebRTC track of a call or a voice agent, any MediaStream,
 * or a node of the page's own Web Audio graph. It is captured, not played (unless `monitor`):
 * the page plays its audio itself, delayed by `latency` if it wants the face in sync. The delay
 * follows the machine as the microphone's does (CaptureSession); each change is reported.
 */
export class AttachSession extends CaptureSession {
  private label = '';

  static async start(
    source: AttachSource, client: InferenceClient, manifest: Manifest, template: Float32Array, ddimSteps: number,
    opts: AttachOptions & { onStatus?: (s: CaptureStatus) => void; onAudio?: (samples: Float32Array) => void; onEnded?: () => void },
  ): Promise<AttachSession> {
    const session = new AttachSession(client, manifest, template, ddimSteps, { onStatus: opts.onStatus, onAudio: opts.onAudio });
    const rate = manifest.sample_rate;
    await session.open(async (onSamples) => {
      const capture = source instanceof AudioNode
        ? await AudioCapture.fromNode(source, rate, onSamples, { monitor: opts.monitor })
        : await AudioCapture.fromStream(source instanceof MediaStream ? source : new MediaStream([source]), rate, onSamples, { monitor: opts.monitor, onEnded: opts.onEnded });
      session.label = capture.label;
      return capture;
    });
    return session;
  }

  /** The track's label, or the node's kind. */
  get sourceLabel(): string {
    return this.label;
  }
}
