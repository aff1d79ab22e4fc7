import { FacePolicyError, type FacePolicyErrorCode } from '../core/errors';
import type { BackendInfo, BackendPreference, FromWorker, GoldenStream, SelfTestResult, ToWorker } from '../core/protocol';
// The one import of workers/ from src/: the worker bundle's entry point.
import InferenceWorker from '../../workers/inference.worker.ts?worker';
import type { LoadedModel } from './model-loader';

export type FramesEvent = Extract<FromWorker, { type: 'frames' }>;

export interface InferenceEvents {
  frames?: (e: FramesEvent) => void;
  done?: (e: { stream: number; frames: number; clampedActions: number }) => void;
  backend?: (info: BackendInfo) => void;
  error?: (e: FacePolicyError & { stream?: number }) => void;
}

/**
 * The page's handle on the inference worker: one model, any number of streams (their steps take
 * turns in the worker). The face player builds on it; it knows nothing about audio devices or
 * rendering.
 */
export class InferenceClient {
  private worker: Worker;
  private nextStream = 1;
  private nextSelfTest = 1;
  private selfTests = new Map<number, (r: SelfTestResult) => void>();
  info?: BackendInfo;
  /** The receivers of worker events: one per face sharing this worker. */
  private listeners = new Set<InferenceEvents>();

  private constructor(worker: Worker) {
    this.worker = worker;
  }

  static async create(model: LoadedModel, template: Float32Array, opts: { backend?: BackendPreference; threads?: number; wasmPaths?: string } = {}): Promise<InferenceClient> {
    const worker = new InferenceWorker({ name: 'facepolicy-inference' });
    const client = new InferenceClient(worker);
    const ready = new Promise<BackendInfo>((resolve, reject) => {
      worker.onmessage = (e: MessageEvent<FromWorker>) => {
        const m = e.data;
        if (m.type === 'ready') resolve(m.info);
        else if (m.type === 'error' && m.fatal) reject(new FacePolicyError(m.code, m.message));
        else client.dispatch(m);
      };
      worker.onerror = (e) => reject(new FacePolicyError('model-load-failed', `The inference worker could not start: ${e.message}`));
    });
    const graphs = { ...model.graphs };
    client.send({
      type: 'init', manifest: model.manifest, graphs, template: template.slice(),
      backend: opts.backend ?? 'auto', threads: opts.threads ?? 0, wasmPaths: opts.wasmPaths,
    }, Object.values(graphs));
    client.info = await ready;
    worker.onmessage = (e: MessageEvent<FromWorker>) => client.dispatch(e.data);
    return client;
  }

  private send(msg: ToWorker, transfer: Transferable[] = []): void {
    this.worker.postMessage(msg, transfer);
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
      case 'done': for (const r of receivers) r.done?.(m); break;
      case 'backend': this.info = m.info; for (const r of receivers) r.backend?.(m.info); break;
      case 'error': {
        const err = Object.assign(new FacePolicyError(m.code as FacePolicyErrorCode, m.message), { stream: m.stream });
        for (const r of receivers) r.error?.(err);
        break;
      }
      case 'selftest': this.selfTests.get(m.id)?.(m.result); this.selfTests.delete(m.id); break;
      case 'ready': break;
    }
  }

  /** Starts a stream from the neutral face and returns its id. */
  start(ddimSteps: number, seed = 1): number {
    const stream = this.nextStream++;
    this.send({ type: 'start', stream, ddimSteps, seed });
    return stream;
  }

  /** Audio at the model's sample rate. A whole-buffer array is transferred (do not reuse it). */
  pushAudio(stream: number, samples: Float32Array): void {
    const own = samples.byteOffset === 0 && samples.byteLength === samples.buffer.byteLength ? samples : samples.slice();
    this.send({ type: 'audio', stream, samples: own }, [own.buffer]);
  }

  end(stream: number): void {
    this.send({ type: 'end', stream });
  }

  stop(stream: number): void {
    this.send({ type: 'stop', stream });
  }

  /** DDIM steps of one stream, or of every open stream. */
  setDdimSteps(steps: number, stream?: number): void {
    this.send({ type: 'config', ddimSteps: steps, stream });
  }

  /** Runs the model's golden streaming case on the backend in use and reports the largest error. */
  selfTest(golden: GoldenStream): Promise<SelfTestResult> {
    const id = this.nextSelfTest++;
    return new Promise((resolve) => {
      this.selfTests.set(id, resolve);
      this.send({ type: 'selftest', id, golden });
    });
  }

  /** Destroys the WebGPU device, as a GPU reset would (for testing the fallback). */
  loseGpuDevice(): void {
    this.send({ type: 'lose-gpu-device' });
  }

  terminate(): void {
    this.worker.terminate();
  }
}
