import { FacePolicyError } from '../core/errors';
import { resolveModelFile } from './model-paths';
import type { GoldenStream } from '../core/protocol';
import { DEFAULT_LIMITS, fetchBinary, verifySha256, type LoadedModel } from './model-loader';

interface GoldenIndex {
  tensors: Record<string, { file: string; dtype: string; shape: number[] }>;
  stream: {
    audio: string; n_frames: number; ddim_steps: number; initial_noise_scale?: number; noise_scale?: number; frames: string; steps: { noise: string }[];
  };
  tolerance: { stream_frames_m: number };
}

/** Fetches a model's golden streaming case (hash-checked like every model file). */
export async function loadGoldenStream(model: LoadedModel): Promise<GoldenStream> {
  const ref = model.manifest.golden?.file;
  if (!ref) throw new FacePolicyError('golden-mismatch', `${model.baseUrl}manifest.json lists no golden vectors`);
  const fetchChecked = async (file: string, field: string) => {
    const url = resolveModelFile(model.baseUrl, field, file);
    const expected = model.manifest.files[file];
    if (!expected) throw new FacePolicyError('manifest-invalid', `manifest.json has no sha256 for ${file}`);
    const data = await fetchBinary(url, fetch, () => {}, { maxBytes: DEFAULT_LIMITS.maxFileBytes });
    await verifySha256(data, expected, url);
    return data;
  };
  const index = JSON.parse(new TextDecoder().decode(await fetchChecked(ref, 'golden.file'))) as GoldenIndex;
  const dir = ref.slice(0, ref.lastIndexOf('/') + 1);
  const tensor = async (key: string) => {
    const t = index.tensors[key];
    if (!t || t.dtype !== 'float32') throw new FacePolicyError('golden-mismatch', `golden index lacks float32 tensor ${key}`);
    return new Float32Array(await fetchChecked(dir + t.file, `${ref} tensors.${key}.file`));
  };
  const s = index.stream;
  return {
    audio: await tensor(s.audio),
    noises: await Promise.all(s.steps.map((st) => tensor(st.noise))),
    frames: await tensor(s.frames),
    nFrames: s.n_frames,
    ddimSteps: s.ddim_steps,
    // Golden runs made before the manifest carried a noise scale used the unscaled prior.
    initialNoiseScale: s.initial_noise_scale ?? s.noise_scale ?? 1,
    tolerance: index.tolerance.stream_frames_m,
  };
}
