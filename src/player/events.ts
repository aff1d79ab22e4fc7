import type { FacePolicyErrorCode } from '../core/errors';
import type { BackendInfo, BackendPreference } from '../core/protocol';
import type { CameraOptions } from '../face/FaceRenderer';
import type { FileSessionStatus } from './file-session';
import type { CaptureStatus } from './capture-session';
import type { MicStatus } from './mic-session';
import type { PushStatus } from './push-session';
import type { LoadProgress } from './model-loader';

export interface FaceOptions {
  /** URL of a model folder (the one holding manifest.json), relative to the page. */
  model?: string;
  /**
   * Load a model folder from another origin than the page's (its server must send CORS headers).
   * Default false: a model folder on another origin is refused.
   */
  allowCrossOrigin?: boolean;
  /** URL of the library's runtime files (ort/, basis/); default: the folder the library was loaded from. */
  assetsBase?: string;
  /**
   * @internal The page's own build bundles onnxruntime-web's files with the worker (the demo), so
   * there is no ort/ folder under `assetsBase`.
   */
  bundledOrt?: boolean;
  /** @internal Milliseconds of silence after which the inference worker counts as hung (tests); default 30 s. */
  workerHangMs?: number;
  /** Largest audio file `playFile` / `playUrl` accept, bytes (default 200 MB), checked before decoding. */
  maxAudioBytes?: number;
  /**
   * Longest audio `playFile` / `playUrl` play, seconds of decoded sound (default 1800). Checked
   * after decoding (a compressed file's length is known only then), before it is copied or played.
   */
  maxAudioSeconds?: number;
  /** DDIM steps per policy step (default: the model's own default). */
  ddimSteps?: number;
  /**
   * Closure guidance (default true): a model that carries it pulls the lips shut where its
   * detector hears /p b m/. False gives the model's plain frames (to compare the two); a model
   * without guidance (`FacePlayer.hasClosureGuidance` false) ignores it.
   */
  closureGuidance?: boolean;
  /**
   * Articulation gain G of a model that carries one (contract section 6b; default: the model's
   * own, see `FacePlayer.hasArticulation`): the emitted frames' larger mouth motion is scaled by
   * about G, small motion is left alone. 1 shows the model's frames as the loop made them; any
   * finite number with 0 < G <= 4. A model without a gain ignores it.
   */
  articulationGain?: number;
  backend?: BackendPreference;
  /** WASM threads (0 = choose; more than 1 needs a cross-origin isolated page). */
  threads?: number;
  /** Background colour (any CSS colour three.js parses). */
  background?: string;
  /**
   * "plain" leaves out the template's KTX2 (Basis) textures and draws it in a clay colour. Needed
   * under a Content-Security-Policy without 'unsafe-eval': three.js's Basis transcoder compiles
   * code at run time. Default "all".
   */
  textures?: 'all' | 'plain';
  camera?: CameraOptions;
  /** Solve the template's ARKit blendshape weights for every frame (in the `frame` event). */
  arkit?: boolean;
  /**
   * Seconds of compute the face allows for on pushed audio beyond the model's look-ahead;
   * default 0.25. The delay of pushed audio (`pushDelay`) is look-ahead + this.
   */
  computeAllowance?: number;
  /** Seconds of animation kept for export (default 120 for files, 30 for the microphone; a minute of the default head is 58 MB). */
  recordSeconds?: number;
}

export interface FrameDetail {
  /** Model frame index (frame 0 is the rest pose); its time is index / fps. */
  index: number;
  /** Seconds into the audio. */
  time: number;
  /** The driven mesh's vertices (vertexCount * 3, its local space). Do not modify. */
  vertices: Float32Array;
  /** 52 weights in 0..1, named by `FacePlayer.arkitNames`, when the `arkit` option is on. */
  arkitWeights?: Float32Array;
}

export interface ReadyDetail {
  backend: BackendInfo;
  model: string;
  vertexCount: number;
  fps: number;
  /** The model's look-ahead, seconds: the least a live source's face can lag its voice. */
  lookahead: number;
  /**
   * Seconds by which the page delays its playback of pushed audio to be in sync with the face:
   * look-ahead + `computeAllowance` (FacePlayer.pushDelay). Attached sources report theirs in `live`, the microphone in `status`.
   */
  pushDelay: number;
}

export interface EndDetail {
  /** 'interrupted': interrupt() cut the utterance (the face eases to rest). */
  reason: 'ended' | 'stopped' | 'interrupted';
  /** Frames recorded (frame 0, the rest pose, included). */
  frames: number;
  /** Times a file's playback paused because the model fell behind (0 on a fast enough machine). */
  stalls: number;
}

export interface ErrorDetail {
  code: FacePolicyErrorCode;
  message: string;
}

/** One policy step's frames arrived from the worker (before they are due on screen). */
export interface StepDetail {
  /** Index of the step's first frame, and how many it brought. */
  first: number;
  frames: number;
  /** Wall time of the step in the worker, and that over the audio time it animates. */
  stepMs: number;
  realTimeFactor: number;
}

/**
 * How the playing source is doing: a file's playback state, or the microphone's delay
 * (`latency`, made up of `lookahead`, `captureBuffer` and compute).
 */
export type StatusDetail = ({ source: 'file' } & FileSessionStatus) | ({ source: 'mic'; device: string } & MicStatus);

/**
 * How audio the page hands over live is doing (the `live` event, once per policy step): an
 * attached track's or node's delay, or pushed audio's media time and delay.
 */
export type LiveStatusDetail = ({ source: 'attach'; device: string } & CaptureStatus) | ({ source: 'push' } & PushStatus);

/** Events a face fires (on the element, or on the FacePlayer of `createFace`). */
export interface FaceEventMap {
  progress: CustomEvent<LoadProgress>;
  ready: CustomEvent<ReadyDetail>;
  backend: CustomEvent<BackendInfo>;
  frame: CustomEvent<FrameDetail>;
  step: CustomEvent<StepDetail>;
  status: CustomEvent<StatusDetail>;
  live: CustomEvent<LiveStatusDetail>;
  error: CustomEvent<ErrorDetail>;
  end: CustomEvent<EndDetail>;
}

/** Audio handed over already decoded. */
export type AudioInput = AudioBuffer | { sampleRate: number; channels: Float32Array[] } | { sampleRate: number; samples: Float32Array };

/** A mono PCM chunk for `push()`: Float32Array samples in ±1, or Int16Array 16-bit PCM. */
export type { PcmChunk } from '../audio/pcm';
/** What `attach()` takes, and its options. */
export type { AttachOptions, AttachSource } from './attach-session';
