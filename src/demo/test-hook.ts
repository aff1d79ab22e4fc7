import type { BackendInfo, SelfTestResult } from '../core/protocol';
import { cacheWritesSettled } from '../player/model-cache';

/**
 * window.__facepolicy: a small, stable view of the app's state for end-to-end tests and for
 * debugging from the console. Read-only apart from reset(); no behaviour depends on it.
 */
export class TestHook {
  ready = false;
  error: { code: string; message: string } | null = null;
  backend: BackendInfo | null = null;
  vertexCount = 0;
  /** Where the load time went (ms): download + sha256, template parse, sessions + warm-up. */
  loadMs: { fetchAndVerify: number; template: number; backend: number } | null = null;
  /** The last load's model files: bytes in all, and of those taken from Cache Storage (hash-checked). */
  modelBytes = { total: 0, fromCache: 0 };
  /** Whether the last load could use Cache Storage (if not, why), and the cached copies it refused. */
  cache: { available: boolean; reason?: string; rejected: string[] } | null = null;
  fps = 0;
  state: 'idle' | 'buffering' | 'playing' | 'ended' | 'stopped' | 'mic' | 'recording' = 'idle';
  framesReceived = 0;
  framesShown = 0;
  stalls = 0;
  micLatency = 0;
  /** File playback: seconds heard, and seconds of audio handed to the model. */
  playbackTime = 0;
  audioSent = 0;
  mouthOpening = 0;
  /** The last decoded file: what the decoder made of it. */
  decoded: { description: string; seconds: number; peak: number } | null = null;
  /** At 30 Hz during a session: playback (or page) time and the mouth opening on show. */
  trace: { t: number; opening: number }[] = [];
  /** Mouth opening of every model frame received in the current session, by frame index. */
  frameOpenings: number[] = [];
  /** Per policy step: wall time and real-time factor. */
  steps: { ms: number; rtf: number }[] = [];
  /** Frames kept for export from the last playback, and the ARKit solve's main-thread ms per frame. */
  animationFrames = 0;
  arkitMs: number[] = [];
  /** The last video recording: its type, whether that is a fallback, its size. */
  recording: { mimeType: string; fallback: boolean; bytes: number } | null = null;
  private latest: Float32Array | null = null;
  selfTest: () => Promise<SelfTestResult> = () => Promise.reject(new Error('not ready'));
  loseGpuDevice: () => void = () => {};
  /** Makes the inference worker fail (tests of its restart): an uncaught error, close(), a hang. */
  crashWorker: (how: 'throw' | 'close' | 'hang') => void = () => {};
  /** Resolves once the model files downloaded by this page are stored in Cache Storage (the failed writes). */
  cacheWrites: () => Promise<string[]> = () => cacheWritesSettled();

  reset(): void {
    this.framesReceived = 0;
    this.framesShown = 0;
    this.stalls = 0;
    this.playbackTime = 0;
    this.audioSent = 0;
    this.trace = [];
    this.frameOpenings = [0]; // frame 0 is the template
    this.steps = [];
    this.animationFrames = 0;
    this.arkitMs = [];
    this.error = null;
  }

  onDisplayed(vertices: Float32Array): void {
    this.latest = vertices;
    this.framesShown++;
  }

  onSampled(t: number, opening: number): void {
    this.mouthOpening = opening;
    if (this.trace.length < 100_000) this.trace.push({ t, opening });
  }

  /** The vertex frame on screen now (a copy). */
  vertices(): number[] {
    return this.latest ? Array.from(this.latest) : [];
  }
}
