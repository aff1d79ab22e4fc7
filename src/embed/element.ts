import type { BackendPreference } from '../core/protocol';
import type { CameraOptions } from '../face/FaceRenderer';
import type { AttachOptions, AttachSource, AudioInput, FaceEventMap, FaceOptions, PcmChunk } from '../player/events';
import { checkGain, FacePlayer } from '../player/face-player';
import type { LoadProgress } from '../player/model-loader';
import { FacePolicyError } from '../core/errors';
import { articulationGainProblem } from '../core/manifest';
import { defineReflectedProperties, upgradeProperties, type FacePolicyProperties } from './attributes';
import { ProgressFraction, type ProgressDetail } from './progress';

export type { ProgressDetail } from './progress';

// Constructed stylesheets: no <style> element, so a strict style-src needs no 'unsafe-inline',
// and nothing leaks into (or in from) the host page.
const css = `
:host { display: inline-block; position: relative; width: 300px; height: 300px; overflow: hidden; contain: content; }
:host([hidden]) { display: none; }
canvas { display: block; width: 100%; height: 100%; touch-action: none; outline: none; }
.status { position: absolute; left: 0; right: 0; bottom: 0; margin: 0; padding: 4px 8px;
  font: 12px/1.4 system-ui, sans-serif; color: #f2f2f2; background: rgba(0, 0, 0, 0.55); }
.status[data-kind="error"] { background: rgba(150, 24, 24, 0.9); }
.status[hidden] { display: none; }
`;
let sheet: CSSStyleSheet | undefined;

/** The events of `<face-policy>`: those of FacePlayer, with `progress` carrying its fraction. */
export type FacePolicyElementEventMap = Omit<FaceEventMap, 'progress'> & { progress: CustomEvent<ProgressDetail> };

const CAMERA_ATTRIBUTES: Record<string, keyof CameraOptions> = {
  'camera-yaw': 'yaw', 'camera-pitch': 'pitch', 'camera-distance': 'distance', 'camera-fov': 'fov',
};

/**
 * `<face-policy model="models/default/" src="speech.wav" autoplay>`: a talking face in a shadow
 * root. Attributes: model, src, autoplay, allow-cross-origin (a model folder on another origin, read at each load), assets (base URL of the library's runtime files),
 * ddim-steps (old name: steps), backend (auto | wasm | webgpu), threads, background, textures (all | plain), arkit, closure-guidance (on | off), articulation-gain (0 < G <= 4; 1: off), camera-yaw, camera-pitch,
 * camera-distance, camera-fov; each is also a property in camelCase (`ddimSteps`, `cameraYaw`, …)
 * that reads and sets the attribute. Events (on the element): progress (with `fraction`, 0..1),
 * ready, backend, frame, step, status, live, error (`code`, `message`), end.
 */
export interface FacePolicyElement extends FacePolicyProperties {}
export class FacePolicyElement extends HTMLElement {
  static observedAttributes = ['model', 'src', 'ddim-steps', 'steps', 'background', 'arkit', 'closure-guidance', 'articulation-gain', ...Object.keys(CAMERA_ATTRIBUTES)];

  private readonly canvas: HTMLCanvasElement;
  private readonly status: HTMLElement;
  private face?: FacePlayer;
  private disposeTimer?: ReturnType<typeof setTimeout>;
  /** The current load's progress (the fraction never goes back within one load). */
  private readonly progress = new ProgressFraction();
  /**
   * The FacePlayer fires its events here; they are fired on the element, `progress` with its
   * fraction added and a last `progress` of exactly 1 just before `ready`.
   */
  private readonly relay: EventTarget = { dispatchEvent: (e: Event) => this.relayEvent(e), addEventListener() {}, removeEventListener() {} };

  constructor() {
    super();
    const root = this.attachShadow({ mode: 'open' });
    if (!sheet) { sheet = new CSSStyleSheet(); sheet.replaceSync(css); }
    root.adoptedStyleSheets = [sheet];
    this.canvas = document.createElement('canvas');
    this.canvas.setAttribute('part', 'canvas');
    this.canvas.setAttribute('aria-label', 'Animated 3D face');
    this.status = document.createElement('p');
    this.status.className = 'status';
    this.status.setAttribute('part', 'status');
    this.status.setAttribute('role', 'status');
    this.status.hidden = true;
    root.append(this.canvas, this.status);
  }

  override addEventListener<K extends keyof FacePolicyElementEventMap>(type: K, listener: (this: FacePolicyElement, e: FacePolicyElementEventMap[K]) => void, options?: boolean | AddEventListenerOptions): void;
  override addEventListener<K extends keyof HTMLElementEventMap>(type: K, listener: (this: FacePolicyElement, e: HTMLElementEventMap[K]) => void, options?: boolean | AddEventListenerOptions): void;
  override addEventListener(type: string, listener: EventListenerOrEventListenerObject, options?: boolean | AddEventListenerOptions): void;
  override addEventListener(type: string, listener: EventListenerOrEventListenerObject, options?: boolean | AddEventListenerOptions): void {
    super.addEventListener(type, listener, options);
  }

  override removeEventListener<K extends keyof FacePolicyElementEventMap>(type: K, listener: (this: FacePolicyElement, e: FacePolicyElementEventMap[K]) => void, options?: boolean | EventListenerOptions): void;
  override removeEventListener<K extends keyof HTMLElementEventMap>(type: K, listener: (this: FacePolicyElement, e: HTMLElementEventMap[K]) => void, options?: boolean | EventListenerOptions): void;
  override removeEventListener(type: string, listener: EventListenerOrEventListenerObject, options?: boolean | EventListenerOptions): void;
  override removeEventListener(type: string, listener: EventListenerOrEventListenerObject, options?: boolean | EventListenerOptions): void {
    super.removeEventListener(type, listener, options);
  }

  /** The FacePlayer behind the element (created when the element is connected). */
  get player(): FacePlayer | undefined {
    return this.face;
  }

  private options(): FaceOptions {
    const num = (name: string) => (this.hasAttribute(name) ? Number(this.getAttribute(name)) : undefined);
    const camera: CameraOptions = {};
    for (const [attr, key] of Object.entries(CAMERA_ATTRIBUTES)) if (this.hasAttribute(attr)) camera[key] = num(attr);
    return {
      model: this.getAttribute('model') ?? undefined,
      assetsBase: this.getAttribute('assets') ?? undefined,
      allowCrossOrigin: this.hasAttribute('allow-cross-origin'),
      ddimSteps: num(this.hasAttribute('ddim-steps') ? 'ddim-steps' : 'steps'),
      backend: (this.getAttribute('backend') as BackendPreference | null) ?? undefined,
      threads: num('threads'),
      background: this.getAttribute('background') ?? undefined,
      textures: this.getAttribute('textures') === 'plain' ? 'plain' : 'all',
      arkit: this.hasAttribute('arkit'),
      closureGuidance: this.closureGuidance,
      articulationGain: this.articulationGain ?? undefined,
      camera,
    };
  }

  connectedCallback(): void {
    clearTimeout(this.disposeTimer);
    if (this.face) return;
    upgradeProperties(this);
    const opts = this.options();
    if (opts.backend && !['auto', 'wasm', 'webgpu'].includes(opts.backend)) {
      this.showStatus('error', `backend="${opts.backend}" is not one of auto, wasm, webgpu.`);
      opts.backend = 'auto';
    }
    // A gain out of range is reported (an `error` event, shown) and the model's own gain plays.
    const gain = opts.articulationGain;
    if (gain !== undefined && articulationGainProblem(gain)) opts.articulationGain = undefined;
    this.face = new FacePlayer(this.canvas, opts, this.relay);
    this.addEventListener('progress', this.onProgress);
    this.addEventListener('ready', this.onReady);
    this.addEventListener('error', this.onError);
    if (opts.articulationGain !== gain) this.guard(() => checkGain(gain));
    if (opts.model) void this.loadModel();
  }

  disconnectedCallback(): void {
    // Moving the element in the DOM disconnects and reconnects it in one task: keep the face then.
    this.disposeTimer = setTimeout(() => {
      this.face?.dispose();
      this.face = undefined;
      this.removeEventListener('progress', this.onProgress);
      this.removeEventListener('ready', this.onReady);
      this.removeEventListener('error', this.onError);
    }, 0);
  }

  attributeChangedCallback(name: string, old: string | null, value: string | null): void {
    const face = this.face;
    if (!face || old === value) return;
    if (name === 'model' && value) void this.loadModel();
    else if (name === 'src' && value && this.hasAttribute('autoplay') && face.ready) void this.playUrl(value).catch(() => {});
    else if (name === 'ddim-steps' || name === 'steps') {
      const steps = this.ddimSteps ?? face.manifest?.scheduler.ddim_steps; // ddim-steps, else steps, else the model's
      if (steps !== undefined && (name === 'ddim-steps' || !this.hasAttribute('ddim-steps'))) this.guard(() => face.setDdimSteps(steps));
    }
    else if (name === 'background' && value) face.setBackground(value);
    else if (name === 'arkit') this.guard(() => face.setArkit(value !== null));
    else if (name === 'closure-guidance') face.closureGuidance = this.closureGuidance;
    else if (name === 'articulation-gain') this.guard(() => { face.articulationGain = this.articulationGain ?? undefined; });
    else if (name in CAMERA_ATTRIBUTES) face.setCamera({ [CAMERA_ATTRIBUTES[name]]: value === null ? undefined : Number(value) });
  }

  private async loadModel(): Promise<void> {
    this.progress.reset();
    try {
      this.face!.setAllowCrossOrigin(this.hasAttribute('allow-cross-origin')); // as it is now, not when connected
      await this.face!.load(this.getAttribute('model')!);
    } catch {
      return; // shown and fired as `error`
    }
    const src = this.getAttribute('src');
    if (src && this.hasAttribute('autoplay')) await this.playUrl(src).catch(() => {});
  }

  private guard(fn: () => void): void {
    try {
      fn();
    } catch (e) {
      if (e instanceof FacePolicyError) this.dispatchEvent(new CustomEvent('error', { detail: { code: e.code, message: e.message } }));
      else this.showStatus('error', (e as Error).message);
    }
  }

  private requireFace(): FacePlayer {
    if (!this.face) throw new Error('<face-policy> is not in the document yet: append it before calling its methods.');
    return this.face;
  }

  /** Loads a model folder (default: the `model` attribute). */
  load(modelUrl?: string): Promise<void> {
    if (modelUrl) this.setAttribute('model', modelUrl); // attributeChangedCallback loads it
    if (modelUrl) return this.requireFace().loaded();
    this.progress.reset();
    const face = this.requireFace();
    face.setAllowCrossOrigin(this.hasAttribute('allow-cross-origin'));
    return face.load();
  }

  playFile(file: Blob, name?: string): Promise<void> {
    return this.requireFace().playFile(file, name);
  }

  /** Plays an audio URL (default: the `src` attribute). */
  playUrl(url = this.getAttribute('src') ?? ''): Promise<void> {
    return this.requireFace().playUrl(url);
  }

  playBuffer(audio: AudioInput): Promise<void> {
    return this.requireFace().playBuffer(audio);
  }

  startMic(): Promise<void> {
    return this.requireFace().startMic();
  }

  /** Drives the face from a MediaStream, a MediaStreamTrack (e.g. WebRTC) or an AudioNode (FacePlayer.attach). */
  attach(source: AttachSource, opts?: AttachOptions): Promise<void> {
    return this.requireFace().attach(source, opts);
  }

  /** Animates a mono PCM chunk as it arrives (FacePlayer.push). */
  push(chunk: PcmChunk, sampleRate: number): void {
    this.requireFace().push(chunk, sampleRate);
  }

  /** The pushed utterance is complete (FacePlayer.end). */
  end(): void {
    this.face?.end();
  }

  /** Stops the current utterance at once; the face eases to rest (FacePlayer.interrupt). */
  interrupt(): void {
    this.face?.interrupt();
  }

  /** Seconds the face lags the audio it is given now (FacePlayer.inputDelay; 0 for files). */
  get inputDelay(): number {
    return this.face?.inputDelay ?? 0;
  }

  /** Seconds to delay the page's playback of pushed audio by (FacePlayer.pushDelay); undefined before a model is loaded. */
  get pushDelay(): number | undefined {
    return this.face?.pushDelay;
  }

  stop(): void {
    this.face?.stop();
  }

  exportGltf(opts?: Parameters<FacePlayer['exportGltf']>[0]): Promise<Blob> {
    return this.requireFace().exportGltf(opts);
  }

  exportFrames(opts?: Parameters<FacePlayer['exportFrames']>[0]): Blob {
    return this.requireFace().exportFrames(opts);
  }

  /** Replays the last animation with its sound and records this face as a WebM video. */
  recordWebM(): ReturnType<FacePlayer['recordWebM']> {
    return this.requireFace().recordWebM();
  }

  private showStatus(kind: 'info' | 'error', text: string): void {
    this.status.hidden = false;
    this.status.dataset.kind = kind;
    this.status.textContent = text;
  }

  private relayEvent(e: Event): boolean {
    if (e.type === 'progress') {
      return this.dispatchEvent(new CustomEvent('progress', { detail: this.progress.bytes((e as CustomEvent<LoadProgress>).detail) }));
    }
    if (e.type === 'ready') this.dispatchEvent(new CustomEvent('progress', { detail: this.progress.ready() }));
    return this.dispatchEvent(new CustomEvent(e.type, { detail: (e as CustomEvent).detail }));
  }

  private readonly onProgress = (e: Event) => {
    const p = (e as CustomEvent<ProgressDetail>).detail;
    this.showStatus('info', `Loading model… ${Math.round(p.fraction * 100)} % (${(p.loaded / 1e6).toFixed(1)} of ${(p.total / 1e6).toFixed(1)} MB)`);
  };

  private readonly onReady = () => {
    this.status.hidden = true;
  };

  private readonly onError = (e: Event) => {
    this.showStatus('error', (e as CustomEvent<{ message: string }>).detail.message);
  };
}

defineReflectedProperties(FacePolicyElement.prototype);

/** Registers the element under `name` (default `face-policy`); a second call is a no-op. */
export function defineFacePolicyElement(name = 'face-policy'): void {
  if (!customElements.get(name)) customElements.define(name, class extends FacePolicyElement {});
}

declare global {
  // Types only: document.querySelector('face-policy') is a FacePolicyElement.
  interface HTMLElementTagNameMap { 'face-policy': FacePolicyElement }
}
