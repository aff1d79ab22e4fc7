/**
 * Messages between the page and the inference worker. The worker owns onnxruntime-web and the
 * face's state; the page owns audio, clocks and rendering. Frames travel as transferable
 * Float32Arrays (n_act frames of vertex_count*3 floats, the driven mesh's local space).
 */
import type { FacePolicyErrorCode } from './errors';
import type { Manifest } from './manifest';

export type Backend = 'webgpu' | 'wasm';
export type BackendPreference = 'auto' | Backend;

export type ToWorker =
  | {
      type: 'init';
      manifest: Manifest;
      /** The model's graphs; `closure` only for a model with closure guidance (contract section 6a). */
      graphs: Record<'audio_encoder' | 'perception' | 'denoiser', ArrayBuffer> & { closure?: ArrayBuffer };
      /** Rest positions of the driven mesh (vertex_count*3). */
      template: Float32Array;
      /** A guided model's sealed-lips pose (closure.bin: vertex_count x [x, y, z, weight]). */
      closurePose?: Float32Array;
      /** The articulation weights of a model with a gain (articulation.bin: one per vertex). */
      articulationWeights?: Float32Array;
      backend: BackendPreference;
      /** WASM threads; 0 = choose (needs cross-origin isolation to exceed 1). */
      threads: number;
      /** The page's navigator.hardwareConcurrency: the page is what needs a core left to it, and a
       *  page that emulates another machine (tests, devtools) is believed. Default: the worker's. */
      cores?: number;
      /** URL prefix of onnxruntime-web's .mjs/.wasm files (the library build); default: next to the worker. */
      wasmPaths?: string;
    }
  /**
   * Starts a new stream from the neutral face. Other streams go on: several faces share one
   * worker, their steps take turns. A page with one face stops its old stream itself.
   */
  | { type: 'start'; stream: number; ddimSteps: number; seed: number }
  /** Audio at the model's rate, appended to the stream. */
  | { type: 'audio'; stream: number; samples: Float32Array }
  /** No more audio: emit the remaining frames (silence after the end). */
  | { type: 'end'; stream: number }
  | { type: 'stop'; stream: number }
  /**
   * Settings of one stream, or of every open stream when `stream` is left out; a field left out
   * keeps its value. They apply from the stream's next step. `closureGuidance` (contract section
   * 6a; a new stream starts with it on) does nothing on a model without guidance;
   * `articulationGain` (section 6b, 0 < G <= 4; a new stream starts with the model's, 1 is off)
   * does nothing on a model without a gain.
   */
  | { type: 'config'; stream?: number; ddimSteps?: number; closureGuidance?: boolean; articulationGain?: number }
  /** Runs the model's golden streaming case on the current backend (a self-test of this browser). */
  | { type: 'selftest'; id: number; golden: GoldenStream }
  /** Destroys the WebGPU device, exactly what a lost GPU does to a running session (tests). */
  | { type: 'lose-gpu-device' }
  /** Liveness check: the worker answers `pong` (the page restarts a worker that stays silent). */
  | { type: 'ping' }
  /** Tests only: fail as a real fault would (an uncaught error, the worker closing, a hang). */
  | { type: 'test-crash'; how: 'throw' | 'close' | 'hang' };

/** The golden streaming run of a model folder (models/<name>/golden), as the worker needs it. */
export interface GoldenStream {
  audio: Float32Array;
  /** One noise tensor per policy step (horizon * vertex_count * 3). */
  noises: Float32Array[];
  /** x^0 .. x^{n_frames-1}, flat. */
  frames: Float32Array;
  nFrames: number;
  ddimSteps: number;
  /** Standard deviation the run's starting noise was scaled to. */
  initialNoiseScale: number;
  /** Largest allowed vertex error, in the template's units. */
  tolerance: number;
}

export interface SelfTestResult {
  passed: boolean;
  /** Set when the run itself failed. */
  error?: string;
  maxError: number;
  tolerance: number;
  backend: BackendInfo;
  ms: number;
}

export interface BackendInfo {
  backend: Backend;
  /** WebAssembly threads onnxruntime-web runs with (1 on WebGPU). */
  threads: number;
  /** Why that many (core/threads.ts): what was asked, the cores, cross-origin isolation. */
  threadsReason?: string;
  /** Why a preferred backend was not used (or was dropped), when that happened. */
  fallbackReason?: string;
  adapter?: string;
}

export interface StepTiming {
  /** Wall time of the whole step (encoders + K denoiser calls + inverse + accumulate), ms. */
  stepMs: number;
  /** stepMs over the audio duration the step produces. */
  realTimeFactor: number;
  /** Where the step's time went; absent for a step redone on WASM after a WebGPU failure. */
  parts?: StepParts;
}

/** One policy step's wall time by part, ms. */
export interface StepParts {
  audioEncoderMs: number;
  perceptionMs: number;
  /** All K denoiser calls together, and each one. */
  denoiserMs: number;
  denoiserCallMs: number[];
  /** The rest: DDIM updates, action inverse, accumulation, copies. */
  otherMs: number;
}

export type FromWorker =
  | { type: 'ready'; info: BackendInfo }
  | { type: 'backend'; info: BackendInfo }
  | ({
      type: 'frames';
      stream: number;
      /** Index of the first frame in `vertices` (x^first ...). */
      first: number;
      vertices: Float32Array;
      /** Input samples the next step waits for (flow control for the feeder). */
      nextSamplesNeeded: number;
    } & StepTiming)
  /** Every frame of an ended stream has been sent. */
  | { type: 'done'; stream: number; frames: number; clampedActions: number }
  | { type: 'selftest'; id: number; result: SelfTestResult }
  | { type: 'pong' }
  | { type: 'error'; code: FacePolicyErrorCode; message: string; stream?: number; fatal: boolean };
