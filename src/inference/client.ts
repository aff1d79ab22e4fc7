import { FacePolicyError, type FacePolicyErrorCode } from '../errors';
import type { LoadedModel } from '../model/loader';
import type { BackendInfo, BackendPreference, FromWorker, GoldenStream, SelfTestResult, ToWorker } from '../../workers/protocol';
import InferenceWorker from '../../workers/inference.worker.ts?worker';

export interface FramesEvent {
  stream: number;
  first: number;
  vertices: Float32Array;
  nextSamplesNeeded: number;
  stepMs: number;
  realTimeFactor: number;
}

export interface InferenceEvents {
  frames?: (e: FramesEvent) => void;
  done?: (e: { stream: number; frames: number; clampedActions: number }) => void;
  backend?: (info: BackendInfo) => void;
  error?: (e: FacePolicyError & { stream?: number }) => void;
}

/**
 * The page's handle on the inference worker: one model, one stream at a time. This is the API
 * the demo and any embedding build on; it knows nothing about audio devices or rendering.
 */
export class InferenceClient {
  private worker: Worker;
  private nextStream = 1;
  private nextSelfTest = 1;
  private selfTests = new Map<number, (r: SelfTestResult) => void>();
  info?: BackendInfo;
  events: InferenceEvents = {};

  private constructor(worker: Worker) {
    this.worker = worker;
  }

  static async create(model: LoadedModel, template: Float32Array, opts: { backend?: BackendPreference; threads?: number } = {}): Promise<InferenceClient> {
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
      backend: opts.backend ?? 'auto', threads: opts.threads ?? 0,
    }, Object.values(graphs));
    client.info = await ready;
    worker.onmessage = (e: MessageEvent<FromWorker>) => client.dispatch(e.data);
    return client;
  }

  private send(msg: ToWorker, transfer: Transferable[] = []): void {
    this.worker.postMessage(msg, transfer);
  }

  private dispatch(m: FromWorker): void {
    switch (m.type) {
      case 'frames': this.events.frames?.(m); break;
      case 'done': this.events.done?.(m); break;
      case 'backend': this.info = m.info; this.events.backend?.(m.info); break;
      case 'error': {
        const err = Object.assign(new FacePolicyError(m.code as FacePolicyErrorCode, m.message), { stream: m.stream });
        this.events.error?.(err);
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

  setDdimSteps(steps: number): void {
    this.send({ type: 'config', ddimSteps: steps });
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
