import { FacePolicyError } from '../core/errors';
import type { BackendPreference } from '../core/protocol';
import { InferenceClient } from './inference-client';
import { loadModel, type LoadedModel, type LoadProgress } from './model-loader';

export interface ModelRequest {
  /** Absolute URL of the model folder (the one holding manifest.json). */
  modelUrl: string;
  backend: BackendPreference;
  /** WASM threads; 0 = choose. */
  threads: number;
  /** URL prefix of onnxruntime-web's .mjs/.wasm files; undefined: next to the worker (bundled). */
  wasmPaths?: string;
  /** Load a model folder from another origin than the page's (default: same origin only). */
  allowCrossOrigin?: boolean;
  /** @internal Silence (ms) after which the worker counts as hung (tests); default 30 s. */
  workerHangMs?: number;
}

interface Entry {
  refs: number;
  model: Promise<LoadedModel>;
  client?: Promise<InferenceClient>;
  progress: Set<(p: LoadProgress) => void>;
}

/**
 * Every face on a page that asks for the same model (and backend) shares one download, one
 * worker and one set of sessions. Entries are reference-counted: the last face to let go
 * terminates the worker.
 */
const entries = new Map<string, Entry>();

const keyOf = (r: ModelRequest) => JSON.stringify([r.modelUrl, r.backend, r.threads, r.wasmPaths, r.workerHangMs, r.allowCrossOrigin ?? false]);

export class SharedModel {
  private released = false;

  private constructor(private readonly key: string, private readonly entry: Entry, private readonly request: ModelRequest) {}

  static acquire(request: ModelRequest, onProgress?: (p: LoadProgress) => void): SharedModel {
    const key = keyOf(request);
    let entry = entries.get(key);
    if (!entry) {
      const progress = new Set<(p: LoadProgress) => void>();
      const created: Entry = {
        refs: 0,
        progress,
        model: loadModel(request.modelUrl, (p) => { for (const f of progress) f(p); }, fetch, { allowCrossOrigin: request.allowCrossOrigin }),
      };
      // A failed load is not cached: the next face (or a retry) fetches again.
      created.model.catch(() => { if (entries.get(key) === created) entries.delete(key); });
      entries.set(key, created);
      entry = created;
    }
    entry.refs++;
    if (onProgress) entry.progress.add(onProgress);
    return new SharedModel(key, entry, request);
  }

  get model(): Promise<LoadedModel> {
    return this.entry.model;
  }

  /**
   * The shared worker, started by the first face that asks. `rest` is the template's rest pose
   * (every face parses the same template file, so any face's copy will do).
   */
  client(rest: Float32Array): Promise<InferenceClient> {
    // A face disposed while its model was loading must not start a worker nobody will stop.
    if (this.released) return Promise.reject(new FacePolicyError('model-load-failed', 'The face was disposed while its model was loading.'));
    const e = this.entry;
    if (!e.client) {
      e.client = e.model.then((model) => InferenceClient.create(model, rest, {
        backend: this.request.backend,
        threads: this.request.threads,
        wasmPaths: this.request.wasmPaths,
        hangMs: this.request.workerHangMs,
      }));
      e.client.catch(() => { if (entries.get(this.key) === e) entries.delete(this.key); });
    }
    return e.client;
  }

  /** Lets go of the model; the last holder terminates the worker. */
  release(onProgress?: (p: LoadProgress) => void): void {
    if (this.released) return;
    this.released = true;
    const e = this.entry;
    if (onProgress) e.progress.delete(onProgress);
    if (--e.refs > 0) return;
    if (entries.get(this.key) === e) entries.delete(this.key);
    void e.client?.then((c) => c.terminate(), () => {});
  }
}

/** How many workers the embedding holds now (one per distinct model and backend). */
export function sharedWorkerCount(): number {
  let n = 0;
  for (const e of entries.values()) if (e.client) n++;
  return n;
}
