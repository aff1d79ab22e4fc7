import { FacePolicyError, type FacePolicyErrorCode } from '../core/errors';
import type { BackendInfo, BackendPreference, FromWorker, GoldenStream, SelfTestResult, ToWorker } from '../core/protocol';
// The one import of workers/ from src/: the worker bundle's entry point, as a constructor (a form
// an app's bundler recognises and bundles again) and as its URL (for a library on another origin).
import InferenceWorker from '../../workers/inference.worker.ts?worker';
import inferenceWorkerUrl from '../../workers/inference.worker.ts?worker&url';
import type { LoadedModel } from './model-loader';

export type FramesEvent = Extract<FromWorker, { type: 'frames' }>;

export interface InferenceEvents {
  frames?: (e: FramesEvent) => void;
  done?: (e: { stream: number; frames: number; clampedActions: number }) => void;
  backend?: (info: BackendInfo) => void;
  error?: (e: FacePolicyError & { stream?: number }) => void;
}

export interface InferenceOptions {
  backend?: BackendPreference;
  threads?: number;
  wasmPaths?: string;
  /**
   * @internal Milliseconds the worker may stay silent (no answer to a ping, no frames) before it
   * counts as hung. Default 30 s: a policy step takes about 0.1 s on WASM, and even software
   * WebGPU on a loaded 2-core machine answers well inside that.
   */
  hangMs?: number;
}

/** How often the worker is pinged while it is alive. */
const PING_MS = 1000;
const HANG_MS = 30_000;
/** More deaths than this within RESTART_WINDOW_MS: the worker is not restarted again. */
const MAX_RESTARTS = 3;
const RESTART_WINDOW_MS = 60_000;

type InitMessage = Extract<ToWorker, { type: 'init' }>;

/** What a face's streams start with besides their DDIM steps (absent: the worker's default). */
export interface StreamSettings {
  /** Closure guidance (contract section 6a); the worker's default is on for a model that has it. */
  closureGuidance?: boolean;
  /** Articulation gain (contract section 6b, 0 < G <= 4, 1: off); the worker's default is the model's. */
  articulationGain?: number;
}

/**
 * The page's handle on the inference worker: one model, any number of streams (their steps take
 * turns in the worker). The face player builds on it; it knows nothing about audio devices or
 * rendering.
 *
 * The worker is watched for its whole life: an uncaught error in it (its `error` event) or
 * silence past the hang deadline ends every open stream with a `worker-died` / `worker-hung`
 * error, and a fresh worker is started from the model bytes kept here, so the next stream plays.
 */
export class InferenceClient {
  private worker!: Worker;
  private nextStream = 1;
  private nextSelfTest = 1;
  private selfTests = new Map<number, { resolve: (r: SelfTestResult) => void; tolerance: number }>();
  info?: BackendInfo;
  /** The receivers of worker events: one per face sharing this worker. */
  private listeners = new Set<InferenceEvents>();
  /** Streams started and not yet done, stopped or failed: those a dead worker takes down. */
  private open = new Set<number>();
  /** Messages for a worker that is being restarted (sent once it is ready). */
  private queue: [ToWorker, Transferable[]][] | undefined;
  /** When the oldest unanswered ping was sent (undefined: the worker has answered since). */
  private waitingSince?: number;
  private pingTimer?: ReturnType<typeof setInterval>;
  private deaths: number[] = [];
  private terminated = false;
  /** Set once the worker could not be restarted: every later request fails with this. */
  private broken?: FacePolicyError;
  private readonly hangMs: number;
  /** Settings of the streams started inside `withStreamSettings`. */
  private startSettings?: StreamSettings;

  private constructor(private readonly init: InitMessage, opts: InferenceOptions) {
    this.hangMs = opts.hangMs ?? HANG_MS;
  }

  static async create(model: LoadedModel, template: Float32Array, opts: InferenceOptions = {}): Promise<InferenceClient> {
    // The graphs are kept (copies go to each worker), so a dead worker can be replaced.
    const init: InitMessage = {
      type: 'init', manifest: model.manifest, graphs: { ...model.graphs }, template: template.slice(),
      closurePose: model.closurePose?.slice(), articulationWeights: model.articulationWeights?.slice(),
      backend: opts.backend ?? 'auto', threads: opts.threads ?? 0, wasmPaths: opts.wasmPaths,
      cores: navigator.hardwareConcurrency,
    };
    const client = new InferenceClient(init, opts);
    client.info = await client.spawn();
    client.watch();
    return client;
  }

  /** Starts a worker and resolves with its backend once it has built its sessions. */
  private spawn(): Promise<BackendInfo> {
    const worker = startWorker('facepolicy-inference');
    this.worker = worker;
    const ready = new Promise<BackendInfo>((resolve, reject) => {
      worker.onmessage = (e: MessageEvent<FromWorker>) => {
        const m = e.data;
        if (m.type === 'ready') resolve(m.info);
        else if (m.type === 'error' && m.fatal) reject(new FacePolicyError(m.code, m.message));
        else this.dispatch(m);
      };
      worker.onerror = (e) => reject(new FacePolicyError('model-load-failed', `The inference worker could not start: ${e.message}`));
    });
    const graphs = Object.fromEntries(Object.entries(this.init.graphs).map(([k, b]) => [k, b.slice(0)])) as InitMessage['graphs'];
    worker.postMessage({
      ...this.init, graphs, template: this.init.template.slice(), closurePose: this.init.closurePose?.slice(),
      articulationWeights: this.init.articulationWeights?.slice(),
    } satisfies ToWorker, Object.values(graphs));
    return ready.then((info) => {
      worker.onmessage = (e: MessageEvent<FromWorker>) => {
        if (worker !== this.worker) return;
        this.waitingSince = undefined; // any message shows it is alive
        this.dispatch(e.data);
      };
      worker.onerror = (e) => {
        if (worker !== this.worker) return;
        e.preventDefault();
        this.died('worker-died', `The face's inference worker crashed (${e.message || 'an uncaught error'})`);
      };
      return info;
    });
  }

  /**
   * Pings the worker; a ping unanswered (and no other message) for `hangMs` counts as a hang.
   * Measured from the ping, not from the last message, so a page whose timers the browser
   * throttles (a hidden tab ticks once a minute) is not taken for a hung worker.
   */
  private watch(): void {
    this.waitingSince = undefined;
    clearInterval(this.pingTimer);
    this.pingTimer = setInterval(() => {
      if (this.queue || this.terminated) return; // restarting: the new worker is not watched yet
      const now = performance.now();
      // A self-test runs a whole golden stream and posts nothing until it is done.
      if (this.selfTests.size) { this.waitingSince = undefined; return; }
      if (this.waitingSince === undefined) {
        this.waitingSince = now;
        this.worker.postMessage({ type: 'ping' } satisfies ToWorker);
      } else if (now - this.waitingSince > this.hangMs) {
        this.died('worker-hung', `The face's inference worker stopped answering (nothing for ${Math.round(this.hangMs / 1000)} s)`);
      }
    }, Math.min(PING_MS, this.hangMs / 3));
  }

  /** The worker is dead or hung: report it to every open stream, then start a new one. */
  private died(code: 'worker-died' | 'worker-hung', what: string): void {
    if (this.terminated || this.queue) return;
    this.worker.terminate();
    const now = performance.now();
    this.deaths = [...this.deaths.filter((t) => now - t < RESTART_WINDOW_MS), now];
    const restart = this.deaths.length <= MAX_RESTARTS;
    const message = restart
      ? `${what}. The face was restarted: play the file again (or restart the microphone).`
      : `${what}, ${this.deaths.length} times within a minute. The face was not restarted again: reload the page.`;
    const streams = [...this.open];
    this.open.clear();
    const receivers = [...this.listeners];
    if (streams.length) {
      for (const stream of streams) {
        const err = Object.assign(new FacePolicyError(code, message), { stream });
        for (const r of receivers) r.error?.(err);
      }
    } else {
      for (const r of receivers) r.error?.(new FacePolicyError(code, message));
    }
    for (const t of this.selfTests.values()) t.resolve({ passed: false, error: message, maxError: NaN, tolerance: t.tolerance, backend: this.info!, ms: 0 });
    this.selfTests.clear();
    if (!restart) {
      this.broken = new FacePolicyError(code, message);
      clearInterval(this.pingTimer);
      return;
    }
    this.queue = [];
    this.spawn().then((info) => {
      if (this.terminated) return void this.worker.terminate();
      this.info = info;
      const queued = this.queue ?? [];
      this.queue = undefined;
      this.waitingSince = undefined;
      for (const [m, t] of queued) this.worker.postMessage(m, t);
    }, (e: unknown) => {
      this.queue = undefined;
      clearInterval(this.pingTimer);
      this.broken = new FacePolicyError(code, `${what}, and a new one could not be started (${(e as Error).message}). Reload the page.`);
      for (const r of [...this.listeners]) r.error?.(this.broken);
    });
  }

  private send(msg: ToWorker, transfer: Transferable[] = []): void {
    if (this.terminated || this.broken) return;
    if (this.queue) this.queue.push([msg, transfer]);
    else this.worker.postMessage(msg, transfer);
  }

  /** Adds a receiver of worker events; returns the function that removes it. */
  addListener(events: InferenceEvents): () => void {
    this.listeners.add(events);
    return () => this.listeners.delete(events);
  }

  private dispatch(m: FromWorker): void {
    const receivers = [...this.listeners];
    switch (m.type) {
      case 'frames': for (const r of receivers) r.frames?.(m); break;
      case 'done': this.open.delete(m.stream); for (const r of receivers) r.done?.(m); break;
      case 'backend': this.info = m.info; for (const r of receivers) r.backend?.(m.info); break;
      case 'error': {
        if (m.stream !== undefined) this.open.delete(m.stream);
        const err = Object.assign(new FacePolicyError(m.code as FacePolicyErrorCode, m.message), { stream: m.stream });
        for (const r of receivers) r.error?.(err);
        break;
      }
      case 'selftest': this.selfTests.get(m.id)?.resolve(m.result); this.selfTests.delete(m.id); break;
      case 'ready': case 'pong': break;
    }
  }

  /** Starts a stream from the neutral face and returns its id. */
  start(ddimSteps: number, seed = 1): number {
    const stream = this.nextStream++;
    if (this.broken) {
      const err = Object.assign(new FacePolicyError(this.broken.code, this.broken.message), { stream });
      queueMicrotask(() => { for (const r of [...this.listeners]) r.error?.(err); });
      return stream;
    }
    this.open.add(stream);
    this.send({ type: 'start', stream, ddimSteps, seed });
    // Sent right behind `start`, before any audio of the stream, so even its first step has them.
    const settings = this.startSettings;
    if (settings?.closureGuidance !== undefined || settings?.articulationGain !== undefined) {
      this.send({ type: 'config', stream, closureGuidance: settings.closureGuidance, articulationGain: settings.articulationGain });
    }
    return stream;
  }

  /**
   * Runs `fn`, and every stream it starts synchronously begins with `settings`. Sessions start
   * their own streams and a file session sends audio in the same call, so settings sent after
   * `fn` returned could arrive after the stream's first step; several faces share this client,
   * so the settings belong to the call, not to the client.
   */
  withStreamSettings<T>(settings: StreamSettings, fn: () => T): T {
    const outer = this.startSettings;
    this.startSettings = settings;
    try {
      return fn();
    } finally {
      this.startSettings = outer;
    }
  }

  /** Audio at the model's sample rate. A whole-buffer array is transferred (do not reuse it). */
  pushAudio(stream: number, samples: Float32Array): void {
    if (!this.open.has(stream)) return; // ended by a dead worker: the new one never heard of it
    const own = samples.byteOffset === 0 && samples.byteLength === samples.buffer.byteLength ? samples : samples.slice();
    this.send({ type: 'audio', stream, samples: own }, [own.buffer]);
  }

  end(stream: number): void {
    if (this.open.has(stream)) this.send({ type: 'end', stream });
  }

  stop(stream: number): void {
    if (this.open.delete(stream)) this.send({ type: 'stop', stream });
  }

  /** DDIM steps of one stream, or of every open stream. */
  setDdimSteps(steps: number, stream?: number): void {
    this.send({ type: 'config', ddimSteps: steps, stream });
  }

  /** Closure guidance on or off for one stream, or for every open stream (from its next step). */
  setClosureGuidance(on: boolean, stream?: number): void {
    this.send({ type: 'config', closureGuidance: on, stream });
  }

  /** The articulation gain of one stream, or of every open stream (from its next step). */
  setArticulationGain(gain: number, stream?: number): void {
    this.send({ type: 'config', articulationGain: gain, stream });
  }

  /** Runs the model's golden streaming case on the backend in use and reports the largest error. */
  selfTest(golden: GoldenStream): Promise<SelfTestResult> {
    const id = this.nextSelfTest++;
    return new Promise((resolve) => {
      this.selfTests.set(id, { resolve, tolerance: golden.tolerance });
      this.send({ type: 'selftest', id, golden });
    });
  }

  /** Destroys the WebGPU device, as a GPU reset would (for testing the fallback). */
  loseGpuDevice(): void {
    this.send({ type: 'lose-gpu-device' });
  }

  /**
   * @internal Makes the worker fail as a real fault would (tests): `throw` an uncaught error
   * (its `error` event), `close` itself (it goes silent), or `hang` in a busy loop.
   */
  crashWorker(how: 'throw' | 'close' | 'hang'): void {
    this.send({ type: 'test-crash', how });
  }

  terminate(): void {
    this.terminated = true;
    clearInterval(this.pingTimer);
    this.worker.terminate();
  }
}

/**
 * The inference worker. A browser starts a worker only from the page's own origin, so when the
 * library is served from another one (a CDN), the worker is a same-origin blob: module that
 * imports the real one: it runs with the CDN's file as its module (its import.meta.url, so its
 * chunks and onnxruntime's files resolve there), fetched with CORS. The page's CSP must then allow
 * `worker-src blob:` and the CDN's origin in `script-src`, `worker-src` and `connect-src`.
 */
function startWorker(name: string): Worker {
  const target = new URL(inferenceWorkerUrl, location.href);
  if (target.origin === location.origin) return new InferenceWorker({ name });
  const boot = URL.createObjectURL(new Blob([`import ${JSON.stringify(target.href)};\n`], { type: 'text/javascript' }));
  const worker = new Worker(boot, { type: 'module', name });
  // The blob is needed until the worker has fetched it: its first message or error says so.
  const revoke = () => URL.revokeObjectURL(boot);
  worker.addEventListener('message', revoke, { once: true });
  worker.addEventListener('error', revoke, { once: true });
  return worker;
}
