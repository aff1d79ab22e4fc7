import * as THREE from 'three';
import { decodeAudioFile } from '../audio/decode';
import type { DecodedAudio } from '../audio/wav';
import { FacePolicyError, toFacePolicyError, type FacePolicyErrorCode } from '../errors';
import { FaceRenderer } from '../face/FaceRenderer';
import type { FaceTemplate } from '../face/template';
import type { FramesEvent, InferenceClient } from '../inference/client';
import type { LoadedModel, LoadProgress } from '../model/loader';
import { supportedSteps } from '../model/manifest';
import { FileSession } from '../stream/file-session';
import { MicSession } from '../stream/mic-session';
import type { BackendInfo, BackendPreference } from '../../workers/protocol';
import { createArkitSolver, solveArkitWeights, type ArkitSolver } from '../face/arkit-solve';
import { AnimationRecord, DEFAULT_RECORD_SECONDS, MIC_RECORD_SECONDS } from '../export/animation-record';
import { encodeFramesFile } from '../export/frames-file';
import { exportAnimationGltf, exportTemplateOf } from '../export/gltf-export';
import { ReplaySession } from '../export/replay';
import { recordWebM } from '../export/webm-recorder';
import { defaultAssetsBase } from './assets';
import { SharedModel } from './shared-model';

export interface CameraOptions {
  /** Vertical field of view, degrees (default 30). */
  fov?: number;
  /** Turn around the head, degrees; positive looks from the head's left (default 10). */
  yaw?: number;
  /** Degrees above the eyes (default 3.4). */
  pitch?: number;
  /** Distance as a multiple of the framing distance (default 1). */
  distance?: number;
}

export interface FaceOptions {
  /** URL of a model folder (the one holding manifest.json), relative to the page. */
  model?: string;
  /** URL of the library's runtime files (ort/, basis/); default: the folder the library was loaded from. */
  assetsBase?: string;
  /** DDIM steps per policy step (default: the model's own default). */
  ddimSteps?: number;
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
}

export interface EndDetail {
  reason: 'ended' | 'stopped';
  /** Frames recorded (frame 0, the rest pose, included). */
  frames: number;
  /** Times a file's playback paused because the model fell behind (0 on a fast enough machine). */
  stalls: number;
}

export interface ErrorDetail {
  code: FacePolicyErrorCode;
  message: string;
}

/** Events a face fires (on the element, or on the FacePlayer of `createFace`). */
export interface FaceEventMap {
  progress: CustomEvent<LoadProgress>;
  ready: CustomEvent<ReadyDetail>;
  backend: CustomEvent<BackendInfo>;
  frame: CustomEvent<FrameDetail>;
  error: CustomEvent<ErrorDetail>;
  end: CustomEvent<EndDetail>;
}

/** Audio handed over already decoded. */
export type AudioInput = AudioBuffer | { sampleRate: number; channels: Float32Array[] } | { sampleRate: number; samples: Float32Array };

type Session = FileSession | MicSession;

/** A template parses in well under a second; far longer means its texture transcoder never started. */
const TEMPLATE_TIMEOUT_S = 20;

/** Reports (once) when `p` is still pending after `seconds`; `p` itself is passed through. */
function withWatchdog<T>(p: Promise<T>, seconds: number, onLate: () => void): Promise<T> {
  const timer = setTimeout(onLate, seconds * 1000);
  return p.finally(() => clearTimeout(timer));
}

/**
 * One talking face on a canvas: loads a model (shared with every other face on the page that
 * uses the same one), plays files, decoded buffers or the microphone through the shared worker,
 * and fires events. The custom element and `createFace` are thin wrappers around this.
 */
export class FacePlayer extends EventTarget {
  /** @internal The three.js view (its scene, camera and WebGL renderer). */
  readonly renderer: FaceRenderer;
  private options: FaceOptions;
  private shared?: SharedModel;
  private model?: LoadedModel;
  private client?: InferenceClient;
  private template?: FaceTemplate;
  private rest?: Float32Array;
  private unlisten?: () => void;
  private session?: Session;
  /** The worker has sent every frame of the session's stream. */
  private sessionDone = false;
  /** The sound has ended; the session waits for the worker's last frames (then fires `end`). */
  private finishing = false;
  /** A recorded animation played again for the video recorder (no inference). */
  private replay?: ReplaySession;
  private recording?: AnimationRecord;
  /** Microphone audio of the current recording, batch by batch. */
  private micAudio: Float32Array[] = [];
  private lastWeights?: Float32Array;
  private stalls = 0;
  /** Model frames received but not yet shown (fired as `frame` when their time comes). */
  private pending = new Map<number, Float32Array>();
  private nextFrame = 1;
  private arkit?: ArkitSolver;
  private loading?: Promise<void>;
  private loadError?: FacePolicyError;
  private disposed = false;
  private readonly onProgress = (p: LoadProgress) => this.fire('progress', p);

  /** `target` receives the events (the custom element); by default the player itself. */
  constructor(readonly canvas: HTMLCanvasElement, options: FaceOptions = {}, private readonly target?: EventTarget) {
    super();
    this.options = { ...options };
    this.renderer = new FaceRenderer(canvas);
    if (options.background) this.setBackground(options.background);
    this.renderer.onBeforeRender = () => this.drawFrame();
    this.renderer.start();
  }

  private get events(): EventTarget {
    return this.target ?? this;
  }

  override addEventListener<K extends keyof FaceEventMap>(type: K, listener: (e: FaceEventMap[K]) => void, options?: boolean | AddEventListenerOptions): void;
  override addEventListener(type: string, listener: EventListenerOrEventListenerObject | null, options?: boolean | AddEventListenerOptions): void;
  override addEventListener(type: string, listener: EventListenerOrEventListenerObject | null, options?: boolean | AddEventListenerOptions): void {
    super.addEventListener(type, listener, options);
  }

  private fire<K extends keyof FaceEventMap>(type: K, detail: FaceEventMap[K]['detail']): void {
    this.events.dispatchEvent(new CustomEvent(type, { detail }));
  }

  private fail(e: unknown, fallback: FacePolicyErrorCode, context: string): FacePolicyError {
    const err = toFacePolicyError(e, fallback, context);
    this.fire('error', { code: err.code, message: err.message });
    return err;
  }

  get ready(): boolean {
    return this.client !== undefined;
  }

  get backend(): BackendInfo | undefined {
    return this.client?.info;
  }

  get fps(): number {
    return this.model?.manifest.fps ?? 0;
  }

  /** Names of the weights in `FrameDetail.arkitWeights`. */
  get arkitNames(): readonly string[] {
    return this.arkit?.names ?? [];
  }

  /** Playing a file or the microphone. */
  get playing(): 'file' | 'mic' | null {
    return this.session instanceof FileSession ? 'file' : this.session instanceof MicSession ? 'mic' : null;
  }

  /** Loads a model folder (default: the `model` option); resolves when the face can play. */
  load(modelUrl = this.options.model): Promise<void> {
    if (!modelUrl) return Promise.reject(this.fail(new FacePolicyError('model-load-failed', 'No model given: set the "model" attribute or option to a model folder URL.'), 'model-load-failed', ''));
    this.options.model = modelUrl;
    const run = this.loadNow(modelUrl);
    this.loading = run.catch(() => {});
    return run;
  }

  private async loadNow(modelUrl: string): Promise<void> {
    this.loadError = undefined;
    this.stop();
    this.releaseModel();
    const base = new URL(modelUrl.endsWith('/') ? modelUrl : `${modelUrl}/`, document.baseURI).href;
    const assetsBase = new URL(this.options.assetsBase ?? defaultAssetsBase(), document.baseURI).href;
    const shared = SharedModel.acquire({ modelUrl: base, backend: this.options.backend ?? 'auto', threads: this.options.threads ?? 0, assetsBase }, this.onProgress);
    this.shared = shared;
    try {
      const model = await shared.model;
      const m = model.manifest;
      const template = await withWatchdog(this.renderer.load(model.template, base + m.template.file, {
        drivenMesh: m.template.mesh,
        transcoderPath: new URL('basis/', assetsBase).href,
        compressedTextures: this.options.textures !== 'plain',
      }), TEMPLATE_TIMEOUT_S, () => this.fail(new FacePolicyError('template-invalid',
        `The template ${m.template.file} has not finished loading after ${TEMPLATE_TIMEOUT_S} s. If its textures are KTX2 and this page's ` +
        'Content-Security-Policy has no \'unsafe-eval\', the texture transcoder cannot run: set textures="plain" (the textures option).'), 'template-invalid', ''));
      if (template.vertexCount !== m.vertex_count) {
        throw new FacePolicyError('template-invalid', `${m.template.file} has ${template.vertexCount} vertices in "${m.template.mesh}", the manifest expects ${m.vertex_count}. Re-export the model.`);
      }
      const client = await shared.client(template.restPositions);
      if (this.shared !== shared || this.disposed) return; // replaced or disposed meanwhile
      this.model = model;
      this.template = template;
      this.rest = template.restPositions;
      this.client = client;
      this.applyCamera(template);
      if (this.options.ddimSteps !== undefined) this.checkSteps(this.options.ddimSteps);
      this.arkit = undefined;
      if (this.options.arkit) this.arkitSolver(); // a template without ARKit targets fails now, not mid-stream
      this.unlisten = client.addListener({
        frames: (e) => this.onFrames(e),
        done: (e) => {
          if (!(this.session instanceof FileSession) || e.stream !== this.session.streamId) return;
          this.sessionDone = true;
          this.session.onDone();
          if (this.finishing) this.endSession('ended');
        },
        backend: (info) => this.fire('backend', info),
        error: (e) => {
          if (e.stream !== undefined && e.stream !== this.session?.streamId) return;
          this.fire('error', { code: e.code, message: e.message });
          if (e.stream !== undefined) this.stop();
        },
      });
      this.fire('backend', client.info!);
      this.fire('ready', { backend: client.info!, model: m.name, vertexCount: m.vertex_count, fps: m.fps });
    } catch (e) {
      if (this.disposed || this.shared !== shared) return; // nobody waits for this load any more
      this.releaseModel();
      this.loadError = this.fail(e, 'model-load-failed', `The model ${base} could not be loaded`);
      throw this.loadError;
    }
  }

  private checkSteps(steps: number): void {
    const ok = supportedSteps(this.model!.manifest);
    if (!ok.includes(steps)) throw new FacePolicyError('inference-failed', `This model supports DDIM step counts ${ok.join(', ')}, not ${steps}.`);
  }

  /** Resolves once the model is loaded (rejects if loading failed or none was asked for). */
  async loaded(): Promise<void> {
    if (!this.client && this.loading) await this.loading;
    if (this.client) return;
    if (this.loadError) throw this.loadError;
    throw this.fail(new FacePolicyError('model-load-failed', 'The face has no model yet: call load() (or set the "model" attribute) first.'), 'model-load-failed', '');
  }

  private get steps(): number {
    return this.options.ddimSteps ?? this.model!.manifest.scheduler.default_steps;
  }

  /** Plays an audio file (any format the browser decodes; WAV through our own parser). */
  async playFile(file: Blob, name = (file as File).name ?? 'audio'): Promise<void> {
    await this.loaded();
    let audio: DecodedAudio;
    try {
      audio = await decodeAudioFile(await file.arrayBuffer(), name, new OfflineAudioContext(1, 1, 48000));
    } catch (e) {
      throw this.fail(e, 'audio-corrupt', `${name} could not be played`);
    }
    this.playDecoded(audio);
  }

  /** Fetches and plays an audio file. */
  async playUrl(url: string): Promise<void> {
    await this.loaded();
    const abs = new URL(url, document.baseURI).href;
    let res: Response;
    try {
      res = await fetch(abs);
    } catch (e) {
      throw this.fail(new FacePolicyError('audio-corrupt', `Could not fetch the audio ${abs}: ${(e as Error).message}`), 'audio-corrupt', '');
    }
    if (!res.ok) throw this.fail(new FacePolicyError('audio-corrupt', `Could not fetch the audio ${abs}: HTTP ${res.status} ${res.statusText}.`), 'audio-corrupt', '');
    await this.playFile(await res.blob(), abs.slice(abs.lastIndexOf('/') + 1) || abs);
  }

  /** Plays audio that is already decoded (an AudioBuffer, or channels at a sample rate). */
  async playBuffer(input: AudioInput): Promise<void> {
    await this.loaded();
    const channels = 'getChannelData' in input
      ? Array.from({ length: input.numberOfChannels }, (_, c) => input.getChannelData(c).slice())
      : 'samples' in input ? [input.samples] : input.channels;
    if (!channels.length || !channels[0].length) throw this.fail(new FacePolicyError('audio-empty', 'playBuffer was given no samples.'), 'audio-empty', '');
    if (channels.some((ch) => ch.some((v) => !Number.isFinite(v)))) {
      throw this.fail(new FacePolicyError('audio-corrupt', 'playBuffer was given samples that are NaN or infinite.'), 'audio-corrupt', '');
    }
    this.playDecoded({ sampleRate: input.sampleRate, channels, description: `buffer, ${channels.length} ch, ${input.sampleRate} Hz` });
  }

  private playDecoded(audio: DecodedAudio): void {
    this.stop();
    const m = this.model!.manifest;
    try {
      const s: FileSession = new FileSession(audio, this.client!, m, this.rest!, {
        ddimSteps: this.steps,
        onStatus: (st) => { this.stalls = st.stalls; },
        // The sound is over. On a busy machine the model can still owe a few frames (the clock only
        // stops for a stall between checks): they are still fired and recorded before `end`.
        onEnded: () => {
          if (this.session !== s) return;
          if (this.sessionDone) this.endSession('ended');
          else { this.finishing = true; this.emitFrames(Infinity); }
        },
      });
      this.beginRecording(audio); // frames arrive from the worker later, never before this
      this.setSession(s);
    } catch (e) {
      throw this.fail(e, 'audio-unsupported', 'The audio could not be played');
    }
  }

  /** Drives the face from the microphone until stop(). */
  async startMic(): Promise<void> {
    await this.loaded();
    this.stop();
    const m = this.model!.manifest;
    // The captured audio is joined into the recording when the microphone stops.
    const batches: Float32Array[] = [];
    const seconds = this.options.recordSeconds ?? MIC_RECORD_SECONDS;
    const maxSamples = seconds * m.sample_rate;
    let kept = 0;
    try {
      const s = await MicSession.start(this.client!, m, this.rest!, this.steps, undefined, (samples) => {
        if (kept < maxSamples) { batches.push(samples.slice()); kept += samples.length; }
      });
      this.beginRecording({ sampleRate: m.sample_rate, channels: [], description: 'microphone' }, seconds);
      this.micAudio = batches;
      this.setSession(s);
    } catch (e) {
      throw this.fail(e, 'mic-failed', 'The microphone could not be started');
    }
  }

  /** Stops what is playing (fires `end` with reason "stopped"). */
  stop(): void {
    if (this.replay) this.endReplay();
    if (this.session) this.endSession('stopped');
  }

  /** DDIM steps for what plays now and what plays next. */
  setDdimSteps(steps: number): void {
    if (this.model) this.checkSteps(steps);
    this.options.ddimSteps = steps;
    if (this.session) this.client?.setDdimSteps(steps, this.session.streamId);
  }

  setBackground(color: string): void {
    this.options.background = color;
    this.renderer.scene.background = new THREE.Color(color);
    this.renderer.setVertices(this.renderer.currentVertices()); // redraw
  }

  /** Turns the per-frame ARKit solve (`frame` event's `arkitWeights`) on or off. */
  setArkit(on: boolean): void {
    if (on && this.template) this.arkitSolver();
    this.options.arkit = on;
  }

  setCamera(camera: CameraOptions): void {
    this.options.camera = { ...this.options.camera, ...camera };
    if (this.template) this.applyCamera(this.template);
  }

  /** What has been played since the last play call (frames and audio), for export. */
  get recorded(): AnimationRecord | undefined {
    return this.recording;
  }

  private beginRecording(audio: DecodedAudio, maxSeconds = this.options.recordSeconds ?? DEFAULT_RECORD_SECONDS): void {
    this.recording = new AnimationRecord({
      fps: this.model!.manifest.fps, rest: this.rest!, audio, source: this.model!.manifest.name, maxSeconds,
    });
    this.micAudio = [];
  }

  private requireRecording(): AnimationRecord {
    if (!this.recording) throw this.fail(new FacePolicyError('export-failed', 'There is no animation to export yet: play a file or use the microphone first.'), 'export-failed', '');
    return this.recording;
  }

  private arkitSolver(): ArkitSolver {
    this.arkit ??= createArkitSolver(this.template!);
    return this.arkit;
  }

  /**
   * The played animation as binary glTF: the template's ARKit morph targets animated by the
   * solved weights, and the model's exact vertex animation (docs/export.md).
   */
  async exportGltf(opts: { vertexAnimation?: boolean; arkit?: boolean } = {}): Promise<Blob> {
    const rec = this.requireRecording();
    try {
      const frames = rec.allFrames();
      const solver = opts.arkit === false ? undefined : this.arkitSolver();
      const glb = await exportAnimationGltf({
        template: exportTemplateOf(this.template!), frames, fps: rec.fps,
        weights: solver ? rec.weights(solver) : undefined, names: solver?.names,
        vertexAnimation: opts.vertexAnimation,
      });
      return new Blob([glb], { type: 'model/gltf-binary' });
    } catch (e) {
      throw this.fail(e, 'export-failed', 'The glTF export failed');
    }
  }

  /**
   * Plays the recorded animation again with its sound (the model does not run again) and
   * records this face's canvas and the sound as a WebM video (files and the microphone: its
   * sound is kept while it runs, up to `recordSeconds`). Whatever plays now is stopped first.
   */
  async recordWebM(): Promise<{ blob: Blob; mimeType: string }> {
    const rec = this.requireRecording();
    this.stop();
    let replay: ReplaySession | undefined;
    try {
      replay = new ReplaySession(rec);
      this.replay = replay;
      this.renderer.animating = true;
      const r = await recordWebM({
        canvas: this.canvas, audioContext: replay.context, source: replay.output, durationSec: replay.duration,
        startSound: () => replay!.start(0.05),
      });
      if (this.replay !== replay) throw new FacePolicyError('recording-unsupported', 'The recording was interrupted (the face was stopped or played something else).');
      return { blob: r.blob, mimeType: r.mimeType };
    } catch (e) {
      throw this.fail(e, 'recording-unsupported', 'The video could not be recorded');
    } finally {
      if (replay && this.replay === replay) this.endReplay();
    }
  }

  private endReplay(): void {
    this.replay?.stop();
    this.replay = undefined;
    this.renderer.animating = false;
    if (this.rest) this.renderer.setVertices(this.rest);
  }

  /** The played animation as a frames file (vertices and ARKit weights per frame; docs/export.md). */
  exportFrames(opts: { arkit?: boolean } = {}): Blob {
    const rec = this.requireRecording();
    try {
      const solver = opts.arkit === false ? undefined : this.arkitSolver();
      return encodeFramesFile({
        fps: rec.fps, frames: rec.allFrames(), model: this.model?.manifest.name,
        weights: solver ? rec.weights(solver) : undefined, names: solver?.names,
      });
    } catch (e) {
      throw this.fail(e, 'export-failed', 'The frames export failed');
    }
  }

  private setSession(s: Session): void {
    this.session = s;
    this.pending.clear();
    this.nextFrame = 1;
    this.sessionDone = false;
    this.finishing = false;
    this.stalls = 0;
    this.lastWeights = undefined;
    this.renderer.animating = true;
  }

  private endSession(reason: EndDetail['reason']): void {
    const s = this.session!;
    if (reason === 'ended') this.emitFrames(Infinity); // the last frames, whether drawn or not
    this.session = undefined;
    this.finishing = false;
    this.pending.clear();
    this.renderer.animating = false;
    void s.stop();
    this.client?.stop(s.streamId); // an ended file session leaves a still-running stream to us
    if (s instanceof MicSession && this.recording?.audio) {
      const all = new Float32Array(this.micAudio.reduce((n, b) => n + b.length, 0));
      let o = 0;
      for (const b of this.micAudio) { all.set(b, o); o += b.length; }
      this.recording.audio.channels = [all];
      this.micAudio = [];
    }
    if (this.rest) this.renderer.setVertices(this.rest);
    this.fire('end', { reason, frames: this.recording?.frameCount ?? 0, stalls: this.stalls });
  }

  private onFrames(e: FramesEvent): void {
    const s = this.session;
    if (!s || e.stream !== s.streamId) return;
    s.onFrames(e);
    this.recording?.push(e.first, e.vertices);
    const size = this.rest!.length;
    for (let k = 0; k < e.vertices.length / size; k++) this.pending.set(e.first + k, e.vertices.subarray(k * size, (k + 1) * size));
    if (this.finishing) this.emitFrames(Infinity);
  }

  /** Draws the current display frame and fires `frame` for every model frame now due. */
  private drawFrame(): void {
    if (this.replay) return void this.renderer.setVertices(this.replay.sample());
    const s = this.session;
    if (!s || this.finishing) return;
    this.renderer.setVertices(s.sample());
    const clock = s instanceof FileSession ? s.audibleTime() : performance.now() / 1000;
    this.emitFrames(Math.floor(s.timeline.position(clock)));
  }

  private emitFrames(upTo: number): void {
    const fps = this.model!.manifest.fps;
    for (;;) {
      const index = this.nextFrame;
      if (index > upTo) break;
      const vertices = this.pending.get(index);
      if (!vertices) break;
      this.pending.delete(index);
      this.nextFrame++;
      let arkitWeights: Float32Array | undefined;
      if (this.options.arkit) {
        // Warm-started from the previous frame: fewer sweeps, the same optimum.
        arkitWeights = solveArkitWeights(this.arkitSolver(), vertices, this.lastWeights);
        this.lastWeights = arkitWeights;
      }
      this.fire('frame', { index, time: index / fps, vertices, arkitWeights });
    }
  }

  private applyCamera(template: FaceTemplate): void {
    const c = this.options.camera ?? {};
    const cam = this.renderer.camera;
    template.scene.updateMatrixWorld(true);
    const box = new THREE.Box3().setFromObject(template.driven);
    const center = box.getCenter(new THREE.Vector3());
    const radius = Math.max(...box.getSize(new THREE.Vector3()).toArray()) * 0.5;
    const fov = c.fov ?? 30;
    // The same framing as the demo: the head fills the view at distance 1.
    const dist = (radius / Math.sin(THREE.MathUtils.degToRad(fov / 2))) * 0.95 * 1.018 * (c.distance ?? 1);
    const yaw = THREE.MathUtils.degToRad(c.yaw ?? 10.2), pitch = THREE.MathUtils.degToRad(c.pitch ?? 3.4);
    cam.fov = fov;
    cam.near = dist / 100;
    cam.far = dist * 100;
    cam.position.set(
      center.x + dist * Math.sin(yaw) * Math.cos(pitch),
      center.y + dist * Math.sin(pitch),
      center.z + dist * Math.cos(yaw) * Math.cos(pitch),
    );
    cam.lookAt(center);
    cam.updateProjectionMatrix();
    this.renderer.setVertices(this.renderer.currentVertices()); // redraw
  }

  private releaseModel(): void {
    this.unlisten?.();
    this.unlisten = undefined;
    this.shared?.release(this.onProgress);
    this.shared = undefined;
    this.client = undefined;
    this.model = undefined;
  }

  /** Stops, lets go of the shared model (the last face terminates the worker) and frees WebGL. */
  dispose(): void {
    if (this.disposed) return;
    this.stop();
    this.disposed = true;
    this.releaseModel();
    this.renderer.dispose();
  }
}
