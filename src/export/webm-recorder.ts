import { FacePolicyError } from '../core/errors';
import { webmLastBlockSeconds, withWebMDuration } from './webm-duration';

/** Preferred first: VP8 + Opus plays everywhere WebM plays and encodes fast in software. */
const WEBM_TYPES = ['video/webm;codecs=vp8,opus', 'video/webm;codecs=vp9,opus', 'video/webm'];

/** The WebM type this browser can record; `fallback` when it is not the preferred VP8 + Opus. */
export function pickWebMType(): { mimeType: string; fallback: boolean } {
  if (typeof MediaRecorder === 'undefined') {
    throw new FacePolicyError('recording-unsupported', 'This browser cannot record video (it has no MediaRecorder).');
  }
  const mimeType = WEBM_TYPES.find((t) => MediaRecorder.isTypeSupported(t));
  if (!mimeType) {
    throw new FacePolicyError('recording-unsupported', `This browser cannot record WebM video (none of ${WEBM_TYPES.join(', ')} is supported).`);
  }
  return { mimeType, fallback: mimeType !== WEBM_TYPES[0] };
}

export interface RecordWebMOptions {
  /** The canvas the face is drawn on; it must keep being drawn while recording. */
  canvas: HTMLCanvasElement;
  /** The context whose clock times the recording and whose graph carries the sound. */
  audioContext: AudioContext;
  /** The node whose output is the recording's sound track (connected to a recording tap). */
  source: AudioNode;
  /** Seconds of sound to record, on the audio context's clock. */
  durationSec: number;
  /**
   * Starts the sound; called `leadSec` after the recorder was asked to start, it returns the
   * audio-context time at which the sound starts. Without it the sound is taken to start at once.
   */
  startSound?: () => number | Promise<number>;
  /**
   * Seconds between asking the recorder to start and starting the sound. MediaRecorder begins
   * recording some time after start() (up to ≈ 0.35 s measured on a loaded machine; a 0.15 s lead
   * still cut the sound's first 0.1 s once) and its `start` event is no better a guide (it came
   * 0.6 s after recording had begun, once).
   */
  leadSec?: number;
  /**
   * Seconds recorded past the end: sound reaches the recorder a little after the context clock
   * passes it (measured: the last 0.15–0.2 s were cut without this).
   */
  tailSec?: number;
  fps?: number;
  videoBitsPerSecond?: number;
  signal?: AbortSignal;
}

/**
 * Records the canvas and the sound of `source` into a WebM (MediaRecorder): video from
 * canvas.captureStream, audio from a MediaStreamAudioDestinationNode on the same graph, timed on
 * the audio clock so the file's length is the sound's.
 */
export async function recordWebM(opts: RecordWebMOptions): Promise<{ blob: Blob; mimeType: string; fallback: boolean }> {
  const { mimeType, fallback } = pickWebMType();
  const ctx = opts.audioContext;
  if (!(opts.durationSec > 0)) throw new FacePolicyError('recording-unsupported', `Cannot record ${opts.durationSec} s of video.`);
  const tap = ctx.createMediaStreamDestination();
  opts.source.connect(tap);
  const video = opts.canvas.captureStream(opts.fps ?? 30);
  const stream = new MediaStream([...video.getVideoTracks(), ...tap.stream.getAudioTracks()]);
  const recorder = new MediaRecorder(stream, { mimeType, videoBitsPerSecond: opts.videoBitsPerSecond ?? 2_500_000, audioBitsPerSecond: 128_000 });
  const chunks: Blob[] = [];
  recorder.ondataavailable = (e) => { if (e.data.size > 0) chunks.push(e.data); };
  const stopped = new Promise<void>((resolve, reject) => {
    recorder.onstop = () => resolve();
    recorder.onerror = (e) => reject(new FacePolicyError('recording-unsupported', `Recording failed: ${(e as ErrorEvent).message ?? 'MediaRecorder error'}`));
  });
  const waitUntil = (t: number) => new Promise<void>((resolve) => {
    const poll = () => (ctx.currentTime >= t || opts.signal?.aborted || ctx.state === 'closed' ? resolve() : setTimeout(poll, 10));
    poll();
  });
  let recorded = 0;
  try {
    await ctx.resume(); // its clock times everything below
    const start = ctx.currentTime;
    recorder.start(1000);
    let soundStart = start;
    if (opts.startSound) {
      await waitUntil(start + (opts.leadSec ?? 0.5));
      soundStart = await opts.startSound();
    }
    await waitUntil(soundStart + opts.durationSec + (opts.tailSec ?? 0.25));
    recorder.stop();
    recorded = ctx.currentTime - start;
    await stopped;
  } finally {
    for (const t of stream.getTracks()) t.stop();
    try { opts.source.disconnect(tap); } catch { /* the graph is already gone */ }
  }
  if (opts.signal?.aborted) throw new DOMException('The recording was stopped.', 'AbortError');
  const raw = new Uint8Array(await new Blob(chunks).arrayBuffer());
  // The blocks' own timestamps say how long the file really is (recording starts late by a
  // varying amount); the clock's measure is the fallback.
  const bytes = withWebMDuration(raw, webmLastBlockSeconds(raw) ?? recorded);
  return { blob: new Blob([bytes as Uint8Array<ArrayBuffer>], { type: mimeType }), mimeType, fallback };
}
