import * as THREE from 'three';
import { checkAudioSize, checkSamples, decodeAudioFile, MAX_AUDIO_BYTES, MAX_AUDIO_SECONDS } from '../audio/decode';
import { checkSampleRate, pcmToFloat32, type PcmChunk } from '../audio/pcm';
import type { DecodedAudio } from '../audio/wav';
import { FacePolicyError, toFacePolicyError, type FacePolicyErrorCode } from '../core/errors';
import { articulationGainProblem, supportedSteps, type Manifest } from '../core/manifest';
import type { BackendInfo, SelfTestResult } from '../core/protocol';
import { createArkitSolver, solveArkitWeights, type ArkitSolver } from '../face/arkit-solve';
import { FaceRenderer, type CameraOptions } from '../face/FaceRenderer';
import type { FaceTemplate } from '../face/template';
import { encodeFramesFile } from '../export/frames-file';
import { exportAnimationGltf, exportTemplateOf, type GltfExportInput } from '../export/gltf-export';
import { recordWebM } from '../export/webm-recorder';
import { defaultAssetsBase } from './assets';
import { AnimationRecord, DEFAULT_RECORD_SECONDS, MIC_RECORD_SECONDS } from './animation-record';
import { AudioKeeper } from './audio-keeper';
import { AttachSession, checkAttachSource, type AttachOptions, type AttachSource } from './attach-session';
import { CaptureSession } from './capture-session';
import type { AudioInput, EndDetail, FaceEventMap, FaceOptions } from './events';
import { FileSession } from './file-session';
import { loadGoldenStream } from './golden';
import type { FramesEvent, InferenceClient } from './inference-client';
import { MicSession } from './mic-session';
import { DEFAULT_COMPUTE_ALLOWANCE_S, PushSession } from './push-session';
import { RestEase } from './rest-ease';
import type { LoadedModel, LoadProgress } from './model-loader';
import { ReplaySession } from './replay';
import { SharedModel } from './shared-model';

/** What can play: a file, or live audio (the microphone, an attached source, pushed chunks). */
type Session = FileSession | CaptureSession | PushSession;

/** A template parses in well under a second; far longer means its texture transcoder never started. */
const TEMPLATE_TIMEOUT_S = 20;

/**
 * One talking face on a canvas, the one runtime of the element, `createFace` and the demo page:
 * loads a model (shared with every other face on the page that uses the same one), plays files,
 * decoded buffers or the microphone through the shared worker, records what played for export,
 * and fires events. The custom element, `createFace` and src/demo/ are thin layers over this.
 */
export class FacePlayer extends EventTarget {
  /** @internal The three.js view (its scene, camera and WebGL renderer). */
  readonly renderer: FaceRenderer;
  /** @internal Called with every display frame's vertices (the demo's plot and test hook). */
  onDraw?: (vertices: Float32Array) => void;
  /** @internal Where the last load's time went (ms): download + sha256, template parse, sessions + warm-up. */
  loadMs?: { fetchAndVerify: number; template: number; backend: number };
  /** @internal Main-thread ms of each ARKit solve of the current recording. */
  readonly arkitMs: number[] = [];
  private options: FaceOptions;
  private shared?: SharedModel;
  private model?: LoadedModel;
  private client?: InferenceClient;
  private faceTemplate?: FaceTemplate;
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
  /** Live audio (microphone, attached, pushed) of the current recording, batch by batch. */
  private liveAudio?: AudioKeeper;
  /** The face settling to rest after an interrupt or the end of pushed audio. */
  private ease?: RestEase;
  private lastWeights?: Float32Array;
  private stalls = 0;
  /** Model frames received but not yet shown (fired as `frame` when their time comes). */
  private pending = new Map<number, Float32Array>();
  private nextFrame = 1;
  /** Counts play requests: only the latest one starts playing (an older decode is dropped). */
  private playRequest = 0;
  private arkit?: ArkitSolver;
  private loading?: Promise<void>;
  private loadError?: FacePolicyError;
  private disposed = false;
  private readonly onProgress = (p: LoadProgress) => this.fire('progress', p);

  /** `target` receives the events (the custom element); by default the player itself. */
  constructor(readonly canvas: HTMLCanvasElement, options: FaceOptions = {}, private readonly target?: EventTarget) {
    super();
    if (options.articulationGain !== undefined) checkGain(options.articulationGain);
    this.options = { ...options };
    this.renderer = new FaceRenderer(canvas);
    if (options.background) this.setBackground(options.background);
    if (options.camera) this.renderer.setCamera(options.camera);
    this.renderer.onBeforeRender = () => this.drawFrame();
    this.renderer.start();
  }

  override addEventListener<K extends keyof FaceEventMap>(type: K, listener: (e: FaceEventMap[K]) => void, options?: boolean | AddEventListenerOptions): void;
  override addEventListener(type: string, listener: EventListenerOrEventListenerObject | null, options?: boolean | AddEventListenerOptions): void;
  override addEventListener(type: string, listener: EventListenerOrEventListenerObject | null, options?: boolean | AddEventListenerOptions): void {
    super.addEventListener(type, listener, options);
  }

  private fire<K extends keyof FaceEventMap>(type: K, detail: FaceEventMap[K]['detail']): void {
    (this.target ?? this).dispatchEvent(new CustomEvent(type, { detail }));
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

  /** The loaded model's manifest (contract v2 fields, whichever version the folder has). */
  get manifest(): Manifest | undefined {
    return this.model?.manifest;
  }

  get fps(): number {
    return this.model?.manifest.fps ?? 0;
  }

  /**
   * The model's look-ahead: the audio a policy step needs after the time of its first frame, so
   * the least a live source's face can lag its voice. Undefined until a model is loaded.
   */
  get lookahead(): { samples: number; seconds: number } | undefined {
    const m = this.model?.manifest;
    return m && { samples: m.windows.lookahead_samples, seconds: m.windows.lookahead_samples / m.sample_rate };
  }

  /** The DDIM step counts the model supports, ascending, and the count in use. */
  get ddimStepCounts(): number[] {
    return this.model ? supportedSteps(this.model.manifest) : [];
  }

  get ddimSteps(): number {
    return this.options.ddimSteps ?? this.model?.manifest.scheduler.ddim_steps ?? 0;
  }

  /**
   * Closure guidance for what plays now and what plays next (option `closureGuidance`, default
   * true); a change applies from the stream's next policy step. Kept as set on a model without
   * guidance, where it does nothing (see `hasClosureGuidance`).
   */
  get closureGuidance(): boolean {
    return this.options.closureGuidance ?? true;
  }

  set closureGuidance(on: boolean) {
    this.options.closureGuidance = on;
    if (this.session) this.client?.setClosureGuidance(on, this.session.streamId);
  }

  /** The loaded model carries closure guidance (contract section 6a); false until a model is loaded. */
  get hasClosureGuidance(): boolean {
    return this.model?.manifest.closure !== undefined;
  }

  /**
   * The articulation gain for what plays now and what plays next (option `articulationGain`,
   * default the model's own, 1 before a model is loaded or for a model without one); a change
   * applies from the stream's next policy step. 1 shows the loop's frames unchanged. Refused
   * (FacePolicyError `inference-failed`) unless a finite number with 0 < G <= 4. Setting
   * undefined goes back to the model's. Kept as set on a model without a gain, where it does
   * nothing (see `hasArticulation`).
   */
  get articulationGain(): number {
    return this.options.articulationGain ?? this.model?.manifest.articulation?.gain ?? 1;
  }

  set articulationGain(gain: number | undefined) {
    if (gain !== undefined) checkGain(gain);
    this.options.articulationGain = gain;
    if (this.session) this.client?.setArticulationGain(this.articulationGain, this.session.streamId);
  }

  /** The loaded model carries an articulation gain (contract section 6b); false until a model is loaded. */
  get hasArticulation(): boolean {
    return this.model?.manifest.articulation !== undefined;
  }

  /** Starts a session (its worker stream) with this face's stream settings from its first step. */
  private startStream<T>(start: () => T): T {
    return this.client!.withStreamSettings({ closureGuidance: this.closureGuidance, articulationGain: this.options.articulationGain }, start);
  }

  /** Names of the weights in `FrameDetail.arkitWeights`. */
  get arkitNames(): readonly string[] {
    return this.arkit?.names ?? [];
  }

  /** What plays: a file, the microphone, an attached source or pushed chunks. */
  get playing(): 'file' | 'mic' | 'attach' | 'push' | null {
    const s = this.session;
    return s instanceof FileSession ? 'file' : s instanceof MicSession ? 'mic' : s instanceof AttachSession ? 'attach' : s instanceof PushSession ? 'push' : null;
  }

  /**
   * Seconds the face shows a sound after the audio it was given carries it, for what plays now:
   * the microphone's or an attached source's measured delay (capture buffering + look-ahead +
   * compute; it follows this machine, each step's value is in a `status` / `live` event), pushed
   * audio's fixed `pushDelay`, and 0 for files (played in sync with their sound).
   */
  get inputDelay(): number {
    const s = this.session;
    return s instanceof CaptureSession || s instanceof PushSession ? s.latency : 0;
  }

  /**
   * Seconds a page delays its own playback of pushed audio by, from the first chunk of an
   * utterance, to be in sync with the face: the model's look-ahead + `computeAllowance`.
   */
  get pushDelay(): number | undefined {
    const l = this.lookahead;
    return l && l.seconds + (this.options.computeAllowance ?? DEFAULT_COMPUTE_ALLOWANCE_S);
  }

  /** Whether the next load may fetch a model folder from another origin (the element's `allow-cross-origin`). */
  setAllowCrossOrigin(allow: boolean): void {
    this.options.allowCrossOrigin = allow;
  }

  /** @internal The loaded template (its scene, driven mesh, rest pose and morph targets). */
  get template(): FaceTemplate | undefined {
    return this.faceTemplate;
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
    const wasmPaths = this.options.bundledOrt ? undefined : new URL('ort/', assetsBase).href;
    const shared = SharedModel.acquire({ modelUrl: base, backend: this.options.backend ?? 'auto', threads: this.options.threads ?? 0, wasmPaths, workerHangMs: this.options.workerHangMs, allowCrossOrigin: this.options.allowCrossOrigin }, this.onProgress);
    this.shared = shared;
    try {
      const t0 = performance.now();
      const model = await shared.model;
      const m = model.manifest;
      const tFetched = performance.now();
      // Reported (once) when still pending: a template parses in well under a second.
      const watchdog = setTimeout(() => this.fail(new FacePolicyError('template-invalid',
        `The template ${m.template.file} has not finished loading after ${TEMPLATE_TIMEOUT_S} s. If its textures are KTX2 and this page's ` +
        'Content-Security-Policy has no \'unsafe-eval\', the texture transcoder cannot run: set textures="plain" (the textures option).'), 'template-invalid', ''), TEMPLATE_TIMEOUT_S * 1000);
      const template = await this.renderer.load(model.template, base + m.template.file, {
        drivenMesh: m.template.mesh, transcoderPath: new URL('basis/', assetsBase).href, compressedTextures: this.options.textures !== 'plain',
      }).finally(() => clearTimeout(watchdog));
      if (template.vertexCount !== m.vertex_count) {
        throw new FacePolicyError('template-invalid', `${m.template.file} has ${template.vertexCount} vertices in "${m.template.mesh}", the manifest expects ${m.vertex_count}. Re-export the model.`);
      }
      const tTemplate = performance.now();
      const client = await shared.client(template.restPositions);
      if (this.shared !== shared || this.disposed) return; // replaced or disposed meanwhile
      this.loadMs = { fetchAndVerify: tFetched - t0, template: tTemplate - tFetched, backend: performance.now() - tTemplate };
      this.model = model;
      this.faceTemplate = template;
      this.rest = template.restPositions;
      this.client = client;
      if (this.options.ddimSteps !== undefined) this.checkSteps(this.options.ddimSteps);
      this.arkit = undefined;
      if (this.options.arkit) this.arkitSolver(); // a template without ARKit targets fails now, not mid-stream
      this.unlisten = client.addListener({
        frames: (e) => this.onFrames(e),
        done: (e) => {
          const s = this.session;
          if (!(s instanceof FileSession || s instanceof PushSession) || e.stream !== s.streamId) return;
          if (e.clampedActions > 0) console.warn(`${e.clampedActions} actions were outside the inverse's domain`);
          this.sessionDone = true;
          s.onDone();
          if (this.finishing) this.endSession('ended');
        },
        backend: (info) => this.fire('backend', info),
        error: (e) => {
          if (e.stream !== undefined && e.stream !== this.session?.streamId) return;
          // A dead worker takes the session down with it: say what was playing.
          const playing = e.stream !== undefined && (e.code === 'worker-died' || e.code === 'worker-hung') ? this.recording?.source : undefined;
          this.fire('error', { code: e.code, message: playing ? `Playing ${playing} stopped: ${e.message}` : e.message });
          if (e.stream !== undefined) this.stop();
        },
      });
      this.fire('backend', client.info!);
      this.fire('ready', { backend: client.info!, model: m.name, vertexCount: m.vertex_count, fps: m.fps, lookahead: this.lookahead!.seconds, pushDelay: this.pushDelay! });
    } catch (e) {
      if (this.disposed || this.shared !== shared) return; // nobody waits for this load any more
      this.releaseModel();
      this.loadError = this.fail(e, 'model-load-failed', `The model ${base} could not be loaded`);
      throw this.loadError;
    }
  }

  private checkSteps(steps: number): void {
    const ok = this.ddimStepCounts;
    if (!ok.includes(steps)) throw new FacePolicyError('inference-failed', `This model supports DDIM step counts ${ok.join(', ')}, not ${steps}.`);
  }

  /** Resolves once the model is loaded (rejects if loading failed or none was asked for). */
  async loaded(): Promise<void> {
    if (!this.client && this.loading) await this.loading;
    if (this.client) return;
    if (this.loadError) throw this.loadError;
    throw this.fail(new FacePolicyError('model-load-failed', 'The face has no model yet: call load() (or set the "model" attribute) first.'), 'model-load-failed', '');
  }

  /**
   * Plays an audio file (any format the browser decodes; WAV through our own parser). The last
   * play request wins: a file still decoding when another play (or the microphone) is asked for
   * is dropped, and what plays is stopped only when the new sound is ready.
   */
  async playFile(file: Blob, name = (file as File).name ?? 'audio'): Promise<void> {
    await this.loaded();
    const request = ++this.playRequest;
    let audio: DecodedAudio;
    const maxBytes = this.options.maxAudioBytes ?? MAX_AUDIO_BYTES;
    try {
      checkAudioSize(file.size, name, maxBytes); // before a byte is read
      audio = await decodeAudioFile(await file.arrayBuffer(), name, new OfflineAudioContext(1, 1, 48000), maxBytes, this.options.maxAudioSeconds ?? MAX_AUDIO_SECONDS);
    } catch (e) {
      if (request !== this.playRequest) return;
      throw this.fail(e, 'audio-corrupt', `${name} could not be played`);
    }
    if (request === this.playRequest) this.playDecoded(audio, name);
  }

  /** Fetches and plays an audio file. */
  async playUrl(url: string): Promise<void> {
    await this.loaded();
    const request = ++this.playRequest;
    const abs = new URL(url, document.baseURI).href;
    let res: Response;
    try {
      res = await fetch(abs);
    } catch (e) {
      throw this.fail(new FacePolicyError('audio-corrupt', `Could not fetch the audio ${abs}: ${(e as Error).message}`), 'audio-corrupt', '');
    }
    if (!res.ok) throw this.fail(new FacePolicyError('audio-corrupt', `Could not fetch the audio ${abs}: HTTP ${res.status} ${res.statusText}.`), 'audio-corrupt', '');
    const length = Number(res.headers.get('Content-Length') ?? 0);
    try {
      checkAudioSize(length, abs.slice(abs.lastIndexOf('/') + 1) || abs, this.options.maxAudioBytes ?? MAX_AUDIO_BYTES);
    } catch (e) {
      void res.body?.cancel().catch(() => {});
      throw this.fail(e, 'audio-too-large', '');
    }
    const blob = await res.blob();
    if (request === this.playRequest) await this.playFile(blob, abs.slice(abs.lastIndexOf('/') + 1) || abs);
  }

  /** Plays audio that is already decoded (an AudioBuffer, or channels at a sample rate). */
  async playBuffer(input: AudioInput): Promise<void> {
    await this.loaded();
    ++this.playRequest;
    const channels = 'getChannelData' in input
      ? Array.from({ length: input.numberOfChannels }, (_, c) => input.getChannelData(c).slice())
      : 'samples' in input ? [input.samples] : input.channels;
    if (!channels.length || !channels[0].length) throw this.fail(new FacePolicyError('audio-empty', 'playBuffer was given no samples.'), 'audio-empty', '');
    try {
      checkSamples(channels, 'The buffer given to playBuffer');
    } catch (e) {
      throw this.fail(e, 'audio-corrupt', '');
    }
    this.playDecoded({ sampleRate: input.sampleRate, channels, description: `buffer, ${channels.length} ch, ${input.sampleRate} Hz` }, 'buffer');
  }

  private playDecoded(audio: DecodedAudio, source: string): void {
    this.stop();
    const m = this.model!.manifest;
    try {
      const s: FileSession = this.startStream(() => new FileSession(audio, this.client!, m, this.rest!, {
        ddimSteps: this.ddimSteps,
        onStatus: (st) => {
          this.stalls = st.stalls;
          if (this.session === s) this.fire('status', { source: 'file', ...st });
        },
        // The sound is over. On a busy machine the model can still owe a few frames (the clock only
        // stops for a stall between checks): they are still fired and recorded before `end`.
        onEnded: () => {
          if (this.session !== s) return;
          if (this.sessionDone) this.endSession('ended');
          else { this.finishing = true; this.emitFrames(Infinity); }
        },
      }));
      this.beginRecording(audio, source); // frames arrive from the worker later, never before this
      this.setSession(s);
    } catch (e) {
      throw this.fail(e, 'audio-unsupported', 'The audio could not be played');
    }
  }

  /** Drives the face from the microphone until stop(). */
  async startMic(): Promise<void> {
    await this.loaded();
    try {
      await this.startCapture(async (keeper) => {
        const s: MicSession = await this.startStream(() => MicSession.start(this.client!, this.model!.manifest, this.rest!, this.ddimSteps, (st) => {
          if (this.session === s) this.fire('status', { source: 'mic', device: s.deviceLabel, ...st });
        }, keeper.add));
        return s;
      }, () => 'microphone');
    } catch (e) {
      throw this.fail(e, 'mic-failed', 'The microphone could not be started');
    }
  }

  /**
   * Drives the face from audio the page already has, until stop() or another play request: a
   * MediaStream or MediaStreamTrack (a WebRTC call's remote track, a voice agent's stream) or an
   * AudioNode of the page's own AudioContext. The audio is captured, not played (`monitor: true`
   * plays it too); the face lags it by `inputDelay` (the page can delay its playback by as much).
   * Stops whatever played before. A track that ends ends the session (`end`, reason "ended").
   */
  async attach(source: AttachSource, opts: AttachOptions = {}): Promise<void> {
    let checked: AttachSource;
    try {
      checked = checkAttachSource(source);
    } catch (e) {
      throw this.fail(e, 'audio-unsupported', 'attach()');
    }
    await this.loaded();
    try {
      await this.startCapture(async (keeper) => {
        const s: AttachSession = await this.startStream(() => AttachSession.start(checked, this.client!, this.model!.manifest, this.rest!, this.ddimSteps, {
          monitor: opts.monitor,
          onStatus: (st) => { if (this.session === s) this.fire('live', { source: 'attach', device: s.sourceLabel, ...st }); },
          onAudio: keeper.add,
          onEnded: () => { if (this.session === s) this.endSession('ended'); },
        }));
        return s;
      }, (s) => s.sourceLabel || 'attached audio');
    } catch (e) {
      throw this.fail(e, 'audio-unsupported', 'The audio could not be attached');
    }
  }

  /**
   * A captured live session (the microphone, an attached source) in place of what played: the last
   * request wins, and the captured sound is kept (joined into the recording when the session ends).
   */
  private async startCapture<S extends CaptureSession>(start: (keeper: AudioKeeper) => Promise<S>, label: (s: S) => string): Promise<void> {
    const request = ++this.playRequest;
    this.stop();
    const seconds = this.options.recordSeconds ?? MIC_RECORD_SECONDS;
    const keeper = new AudioKeeper(seconds * this.model!.manifest.sample_rate);
    const s = await start(keeper);
    if (request !== this.playRequest) return void s.stop(); // something else was asked for meanwhile
    this.beginLiveRecording(label(s), seconds, keeper);
    this.setSession(s);
  }

  /**
   * Animates PCM audio as it arrives (a voice agent's stream, a WebSocket): mono chunks of any
   * length, a Float32Array in ±1 or an Int16Array, at `sampleRate` Hz (fixed within an
   * utterance). The face's clock is the pushed audio: frame n is sample n * sampleRate / fps of
   * the utterance, shown `pushDelay` seconds after the first chunk arrived, so a page that starts
   * playing the utterance that much after its first chunk is in sync. The first chunk of an
   * utterance stops whatever played before; `end()` completes the utterance, `interrupt()` cuts it.
   */
  push(chunk: PcmChunk, sampleRate: number): void {
    const current = this.session instanceof PushSession && !this.session.isEnded ? this.session : undefined;
    const where = current?.nextChunkName ?? 'push() chunk 1';
    let samples: Float32Array;
    try {
      if (!this.client) throw new FacePolicyError('model-load-failed', `${where}: the face has no model yet; await face.loaded() before pushing audio.`);
      const rate = checkSampleRate(sampleRate, where);
      samples = pcmToFloat32(chunk, rate, where);
      const s = current ?? this.startPush();
      s.push(samples, rate, samples !== chunk);
    } catch (e) {
      throw this.fail(e, 'audio-unsupported', where);
    }
  }

  /** A new utterance of pushed audio (the last request wins: what played is stopped). */
  private startPush(): PushSession {
    ++this.playRequest;
    this.stop();
    const m = this.model!.manifest;
    const seconds = this.options.recordSeconds ?? MIC_RECORD_SECONDS;
    const keeper = new AudioKeeper(seconds * m.sample_rate);
    const s: PushSession = this.startStream(() => new PushSession(this.client!, m, this.rest!, this.ddimSteps, {
      latency: this.pushDelay!,
      onStatus: (st) => { if (this.session === s) this.fire('live', { source: 'push', ...st }); },
      onAudio: keeper.add,
      onFinished: () => {
        if (this.session !== s) return;
        this.easeToRest();
        this.endSession('ended');
      },
    }));
    this.beginLiveRecording('pushed audio', seconds, keeper);
    this.setSession(s);
    return s;
  }

  /**
   * The pushed utterance is complete: the face shows the frames of everything it was given, then
   * eases to rest and fires `end` (reason "ended"). Without pushed audio playing, nothing happens.
   */
  end(): void {
    if (this.session instanceof PushSession) this.session.end();
  }

  /**
   * Stops the current utterance at once: the face eases to rest (within EASE_SECONDS, 0.12 s, of
   * the call on its clock) and nothing of what was said so far is shown after it (its worker
   * stream is stopped; frames still on their way carry its stream id and are dropped). Pushed
   * audio and files end (`end`, reason "interrupted"; the next push() starts a new utterance);
   * the microphone and an attached source keep listening, and their next sound animates at once
   * from the neutral face. Safe to call at any time, as often as needed.
   */
  interrupt(): void {
    ++this.playRequest; // a file still decoding, or a microphone still opening, is dropped too
    if (this.replay) this.endReplay();
    const s = this.session;
    if (!s) return;
    this.easeToRest();
    if (s instanceof CaptureSession) {
      this.startStream(() => s.restart());
      // A new utterance: its frames count from 1 again, in a new recording.
      const rec = this.recording;
      this.beginLiveRecording(rec?.source ?? 'live audio', this.options.recordSeconds ?? MIC_RECORD_SECONDS, this.liveAudio);
      this.setSession(s);
    } else {
      this.endSession('interrupted');
    }
  }

  /**
   * The face eases from the pose due now to rest, on the face's (page) clock. The pose due, not
   * the last one drawn: on a busy machine the display can be a frame or more behind, and an ease
   * from a stale pose would move the lips again after they had settled.
   */
  private easeToRest(): void {
    if (!this.rest) return;
    this.ease = new RestEase(this.now()?.vertices ?? this.renderer.currentVertices(), this.rest, performance.now() / 1000);
    this.renderer.animating = true;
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
    if (on && this.faceTemplate) this.arkitSolver();
    this.options.arkit = on;
  }

  setCamera(camera: CameraOptions): void {
    this.options.camera = { ...this.options.camera, ...camera };
    this.renderer.setCamera(camera);
  }

  /** What has been played since the last play call (frames and audio), for export. */
  get recorded(): AnimationRecord | undefined {
    return this.recording;
  }

  /** @internal The face due now and the clock it is due on (seconds of the file heard; page seconds otherwise). */
  now(): { time: number; vertices: Float32Array } | undefined {
    const t = performance.now() / 1000;
    const eased = this.ease?.sample(t);
    if (eased) return { time: t, vertices: eased };
    const s = this.replay ?? this.session;
    if (!s) return undefined;
    return { time: s instanceof FileSession || s instanceof ReplaySession ? s.playbackTime : s.clock(), vertices: s.sample() };
  }

  /** @internal Runs the model's golden streaming case on the backend in use (a self-test of this browser). */
  async selfTest(): Promise<SelfTestResult> {
    await this.loaded();
    return this.client!.selfTest(await loadGoldenStream(this.model!));
  }

  /** @internal Makes the inference worker crash, close itself or hang (tests of its restart). */
  crashWorker(how: 'throw' | 'close' | 'hang'): void {
    this.client?.crashWorker(how);
  }

  /** @internal Destroys the worker's WebGPU device, as a GPU reset would (tests of the fallback). */
  loseGpuDevice(): void {
    this.client?.loseGpuDevice();
  }

  private beginRecording(audio: DecodedAudio, source: string, maxSeconds = this.options.recordSeconds ?? DEFAULT_RECORD_SECONDS): void {
    this.recording = new AnimationRecord({ fps: this.model!.manifest.fps, rest: this.rest!, audio, source, maxSeconds });
    this.liveAudio = undefined;
    this.arkitMs.length = 0;
  }

  /** A recording of live audio: its sound is what `keeper` kept, joined in when the session ends. */
  private beginLiveRecording(source: string, seconds: number, keeper?: AudioKeeper): void {
    keeper?.reset();
    this.beginRecording({ sampleRate: this.model!.manifest.sample_rate, channels: [], description: source }, source, seconds);
    this.liveAudio = keeper;
  }

  private requireRecording(): AnimationRecord {
    if (!this.recording) throw this.fail(new FacePolicyError('export-failed', 'There is no animation to export yet: play a file or use the microphone first.'), 'export-failed', '');
    return this.recording;
  }

  private arkitSolver(): ArkitSolver {
    this.arkit ??= createArkitSolver(this.faceTemplate!);
    return this.arkit;
  }

  /**
   * The played animation as binary glTF: the template's ARKit morph targets animated by the
   * solved weights, and the model's exact vertex animation (docs/export.md).
   */
  async exportGltf(opts: { vertexAnimation?: boolean; arkit?: boolean; textureUtils?: GltfExportInput['textureUtils'] } = {}): Promise<Blob> {
    const rec = this.requireRecording();
    try {
      const frames = rec.allFrames();
      const solver = opts.arkit === false ? undefined : this.arkitSolver();
      const glb = await exportAnimationGltf({
        template: exportTemplateOf(this.faceTemplate!), frames, fps: rec.fps,
        weights: solver ? rec.weights(solver) : undefined, names: solver?.names,
        vertexAnimation: opts.vertexAnimation, textureUtils: opts.textureUtils,
      });
      return new Blob([glb], { type: 'model/gltf-binary' });
    } catch (e) {
      throw this.fail(e, 'export-failed', 'The glTF export failed');
    }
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

  /**
   * Plays the recorded animation again with its sound (the model does not run again) and
   * records this face's canvas and the sound as a WebM video (files and the microphone: its
   * sound is kept while it runs, up to `recordSeconds`). Whatever plays now is stopped first.
   * `fallback`: the browser could not record VP8/Opus WebM and `mimeType` is what it made instead.
   */
  async recordWebM(): Promise<{ blob: Blob; mimeType: string; fallback: boolean }> {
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
      return { blob: r.blob, mimeType: r.mimeType, fallback: r.fallback };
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
    this.renderer.animating = this.ease !== undefined; // an ease to rest still draws
    void s.stop();
    this.client?.stop(s.streamId); // an ended file session leaves a still-running stream to us
    if (this.liveAudio && this.recording?.audio) {
      this.recording.audio.channels = [this.liveAudio.joined()];
      this.liveAudio = undefined;
    }
    if (this.rest && !this.ease) this.renderer.setVertices(this.rest);
    this.fire('end', { reason, frames: this.recording?.frameCount ?? 0, stalls: this.stalls });
  }

  private onFrames(e: FramesEvent): void {
    const s = this.session;
    if (!s || e.stream !== s.streamId) return;
    s.onFrames(e);
    const size = this.rest!.length;
    const count = e.vertices.length / size;
    try {
      this.recording?.push(e.first, e.vertices);
    } catch (err) {
      // Export is a side job: a gap in the record must not stop the face.
      console.warn(`Export disabled for this playback: ${(err as Error).message}`);
      this.recording = undefined;
    }
    for (let k = 0; k < count; k++) this.pending.set(e.first + k, e.vertices.subarray(k * size, (k + 1) * size));
    this.fire('step', { first: e.first, frames: count, stepMs: e.stepMs, realTimeFactor: e.realTimeFactor });
    if (this.finishing) this.emitFrames(Infinity);
  }

  /** Draws the current display frame and fires `frame` for every model frame now due. */
  private drawFrame(): void {
    if (this.ease && !this.ease.sample(performance.now() / 1000)) {
      this.ease = undefined; // at rest
      if (!this.session && !this.replay) {
        this.renderer.animating = false;
        if (this.rest) this.renderer.setVertices(this.rest);
        this.onDraw?.(this.rest!);
        return;
      }
    }
    const now = this.finishing ? undefined : this.now();
    if (!now) return;
    this.renderer.setVertices(now.vertices);
    this.onDraw?.(now.vertices);
    const s = this.session;
    if (!s || this.replay) return;
    const clock = s instanceof FileSession ? s.audibleTime() : s.clock();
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
      this.fire('frame', { index, time: index / fps, vertices, arkitWeights: this.options.arkit ? this.solveArkit(vertices) : undefined });
    }
  }

  /** Warm-started from the previous frame: fewer sweeps, the same optimum. */
  private solveArkit(vertices: Float32Array): Float32Array {
    const t0 = performance.now();
    this.lastWeights = solveArkitWeights(this.arkitSolver(), vertices, this.lastWeights);
    if (this.arkitMs.length < 100_000) this.arkitMs.push(performance.now() - t0);
    return this.lastWeights;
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

/** An articulation gain a page asked for, refused with a FacePolicyError unless 0 < G <= 4 and finite. */
export function checkGain(gain: unknown): void {
  const problem = articulationGainProblem(gain);
  if (problem) throw new FacePolicyError('inference-failed', `${problem.replace(/^the/, 'The')}.`);
}
