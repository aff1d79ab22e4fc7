import type * as OrtModule from 'onnxruntime-web';
import { FacePolicyError } from '../src/core/errors';
import { GRAPH_TENSORS, modelGraphNames, type AnyGraphName, type GraphName, type Manifest } from '../src/core/manifest';
import type { PolicyGraphs } from '../src/core/policy';
import type { Backend } from '../src/core/protocol';

export type Ort = typeof OrtModule;

/** The graph files' bytes: the three, and a guided model's closure detector. */
export type GraphBuffers = Record<GraphName, ArrayBuffer> & { closure?: ArrayBuffer };

/**
 * The model's ONNX graphs as onnxruntime-web sessions on one execution provider: the three, and
 * the closure detector when the model has one (then `closure` is defined).
 * `ort` is whichever build the caller imported (WebGPU, WASM, or Node's for tests).
 */
export class OrtGraphs implements PolicyGraphs {
  /** A guided model's closure detector: audio features [H*A] to H probabilities. */
  readonly closure?: (features: Float32Array) => Promise<Float32Array>;

  private constructor(
    private readonly ort: Ort,
    private readonly sessions: Partial<Record<AnyGraphName, OrtModule.InferenceSession>>,
    private readonly manifest: Manifest,
    readonly backend: Backend,
  ) {
    if (sessions.closure) {
      const H = manifest.windows.horizon;
      this.closure = (features) => this.run('closure', { audio_features: this.tensor(features, [1, H, features.length / H]) });
    }
  }

  /** `extra`: session config entries (onnxruntime's session option keys, e.g. session.force_spinning_stop). */
  static async create(ort: Ort, manifest: Manifest, graphs: GraphBuffers, backend: Backend, extra?: Record<string, unknown>): Promise<OrtGraphs> {
    const options: OrtModule.InferenceSession.SessionOptions = {
      executionProviders: [backend],
      graphOptimizationLevel: 'all',
      ...(extra ? { extra } : {}),
    };
    const sessions: Partial<Record<AnyGraphName, OrtModule.InferenceSession>> = {};
    const releaseAll = async () => { for (const s of Object.values(sessions)) await s.release().catch(() => {}); };
    for (const g of modelGraphNames(manifest)) {
      const file = manifest.graphs[g]!.file;
      const bytes = graphs[g];
      if (!bytes) {
        await releaseAll();
        throw new FacePolicyError('model-load-failed', `the manifest names ${file} (graphs.${g}), but its bytes were not handed to the inference sessions`);
      }
      let session: OrtModule.InferenceSession;
      try {
        // Sessions take a copy: the buffers stay usable for a fallback to another backend.
        session = await ort.InferenceSession.create(new Uint8Array(bytes.slice(0)), options);
      } catch (e) {
        await releaseAll();
        throw new FacePolicyError('model-load-failed', `${file} could not be loaded on ${backend}: ${(e as Error).message}`);
      }
      sessions[g] = session;
      const missing = GRAPH_TENSORS[g].inputs.filter((n) => !session.inputNames.includes(n));
      if (missing.length) {
        await releaseAll();
        throw new FacePolicyError('model-load-failed', `${file} lacks the inputs ${missing.join(', ')} that the manifest promises`);
      }
    }
    return new OrtGraphs(ort, sessions, manifest, backend);
  }

  private tensor(data: Float32Array, dims: number[]): OrtModule.Tensor {
    return new this.ort.Tensor('float32', data, dims);
  }

  private async run(g: AnyGraphName, feeds: Record<string, OrtModule.Tensor>): Promise<Float32Array> {
    const out = await this.sessions[g]!.run(feeds);
    const t = out[GRAPH_TENSORS[g].outputs[0]];
    const data = t.data as Float32Array;
    for (const o of Object.values(out)) if (o !== t) o.dispose();
    if (!(data instanceof Float32Array)) throw new FacePolicyError('inference-failed', `${g} returned ${t.type}, expected float32`);
    return data;
  }

  encodeAudio(window: Float32Array): Promise<Float32Array> {
    return this.run('audio_encoder', { audio: this.tensor(window, [1, window.length]) });
  }

  observe(states: Float32Array, features: Float32Array): Promise<Float32Array> {
    const w = this.manifest.windows;
    return this.run('perception', {
      states: this.tensor(states, [1, w.n_obs, this.manifest.vertex_count, 3]),
      audio_features: this.tensor(features, [1, w.horizon, features.length / w.horizon]),
    });
  }

  predictNoise(noisy: Float32Array, timestep: number, observation: Float32Array): Promise<Float32Array> {
    const H = this.manifest.windows.horizon;
    return this.run('denoiser', {
      noisy_actions: this.tensor(noisy, [1, H, noisy.length / H]),
      timestep: new this.ort.Tensor('int64', BigInt64Array.from([BigInt(timestep)]), [1]),
      observation: this.tensor(observation, [1, H, observation.length / H]),
    });
  }

  async release(): Promise<void> {
    for (const s of Object.values(this.sessions)) await s.release().catch(() => {});
  }
}
