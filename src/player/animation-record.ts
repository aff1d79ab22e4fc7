import type { DecodedAudio } from '../audio/wav';
import { FacePolicyError } from '../core/errors';
import { solveArkitWeights, type ArkitSolver } from '../face/arkit-solve';

export interface AnimationRecordOptions {
  fps: number;
  /** The template's rest positions: frame 0 of every stream. */
  rest: Float32Array;
  /** The sound that was played with it (file playback), for the video recording. */
  audio?: DecodedAudio;
  /** What was played, for file names. */
  source?: string;
  /** Keep at most this many seconds (32 KB per frame: 120 s is 116 MB); later frames are dropped. */
  maxSeconds?: number;
}

/** Default cap of a recording: two minutes, 116 MB of frames for the 2694-vertex head. */
export const DEFAULT_RECORD_SECONDS = 120;
/**
 * Cap of a microphone session's recording: a live session has no end, and its first 30 s
 * (29 MB; also the longest vertex animation the glTF export writes) are what an export can use.
 */
export const MIC_RECORD_SECONDS = 30;

/**
 * The frames of one playback, as the worker delivered them (frame k belongs to time k / fps), kept
 * so the animation can be exported or recorded after it played. Frames are kept by reference, not
 * copied: the worker transfers a fresh buffer per step. Their ARKit weights are solved on demand.
 */
export class AnimationRecord {
  readonly fps: number;
  readonly audio?: DecodedAudio;
  readonly source: string;
  readonly maxFrames: number;
  /** Frames arrived after the cap and were not kept. */
  truncated = false;
  private readonly frames: Float32Array[];
  private readonly solved: Float32Array[] = [];

  constructor(opts: AnimationRecordOptions) {
    this.fps = opts.fps;
    this.audio = opts.audio;
    this.source = opts.source ?? 'animation';
    this.maxFrames = Math.max(1, Math.round((opts.maxSeconds ?? DEFAULT_RECORD_SECONDS) * opts.fps) + 1);
    this.frames = [opts.rest];
  }

  /** Frames `first .. first + count - 1` from one flat buffer (a FramesEvent's vertices). */
  push(first: number, vertices: Float32Array): void {
    const size = this.frames[0].length;
    if (vertices.length % size !== 0) {
      throw new FacePolicyError('export-failed', `A frames message of ${vertices.length} values is not a whole number of ${size / 3}-vertex frames.`);
    }
    if (first !== this.frames.length && !this.truncated) {
      throw new FacePolicyError('export-failed', `Frames arrived out of order: expected frame ${this.frames.length}, got ${first}.`);
    }
    for (let k = 0; k < vertices.length / size; k++) {
      if (this.frames.length >= this.maxFrames) { this.truncated = true; return; }
      this.frames.push(vertices.subarray(k * size, (k + 1) * size));
    }
  }

  get frameCount(): number {
    return this.frames.length;
  }

  /** Seconds from frame 0 to the last frame. */
  get duration(): number {
    return (this.frames.length - 1) / this.fps;
  }

  frame(k: number): Float32Array {
    return this.frames[k];
  }

  /** All frames kept so far (the array is a copy; the frames are not). */
  allFrames(): Float32Array[] {
    return this.frames.slice();
  }

  /**
   * ARKit weights of every frame, solving only the ones not solved yet. Each solve starts from
   * the previous frame's weights, which converges in fewer sweeps (same optimum).
   */
  weights(solver: ArkitSolver): Float32Array[] {
    for (let k = this.solved.length; k < this.frames.length; k++) {
      this.solved.push(solveArkitWeights(solver, this.frames[k], this.solved[k - 1]));
    }
    return this.solved.slice();
  }
}
