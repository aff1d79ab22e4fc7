import { FacePolicyError } from './errors';
import { modelPathProblem } from './model-paths';
import { StreamWindows } from './windows';

/**
 * The model contract (docs/model-contract.md), as the browser reads it. Everything the runtime
 * knows about a model comes from here; `validateManifest` refuses anything inconsistent before a
 * single graph is loaded, so a bad export fails with a message instead of a garbled face.
 * Versions 1 and 2 are read; the result always has version 2's fields (`scheduler.ddim_steps`,
 * `windows.lookahead_samples`). The `config` block is provenance only: nothing here reads it.
 */
export const SCHEMA_VERSIONS_READ = [1, 2];

export interface TensorSpec {
  name: string;
  shape: (number | string)[];
  dtype: 'float32' | 'int64';
}

export interface GraphSpec {
  file: string;
  inputs: TensorSpec[];
  outputs: TensorSpec[];
}

export interface Manifest {
  schema_version: number;
  name: string;
  trained: boolean;
  fps: number;
  sample_rate: number;
  vertex_count: number;
  windows: {
    horizon: number;
    n_obs: number;
    n_act: number;
    executed_slice: [number, number];
    audio_left: number;
    audio_right: number;
    audio_window: number;
    /** Audio a step needs after its first emitted frame's time (v2; computed for v1). */
    lookahead_samples: number;
  };
  actions: { eps: number; beta: number; leak: number };
  scheduler: {
    type: 'ddim';
    eta: number;
    prediction: 'epsilon';
    train_timesteps: number;
    alphas_cumprod: number[];
    /** alpha-bar after the last DDIM step (1: the clean sample). */
    final_alphas_cumprod: number;
    /** DDIM steps per policy step unless the page asks for others (v1: `default_steps`). */
    ddim_steps: number;
    /** Standard deviation of DDIM's starting sample (a sampling temperature); absent = 1. */
    initial_noise_scale?: number;
    timesteps: Record<string, number[]>;
  };
  graphs: { audio_encoder: GraphSpec; perception: GraphSpec; denoiser: GraphSpec };
  template: { file: string; mesh: string; sha256?: string };
  regions: { lip: number[]; upper_face: number[] };
  golden?: { file: string };
  files: Record<string, string>;
}

/** The tensor names the streaming loop feeds and reads (fixed by the contract, not the model). */
export const TENSORS = {
  audio_encoder: { inputs: ['audio'], outputs: ['audio_features'] },
  perception: { inputs: ['states', 'audio_features'], outputs: ['observation'] },
  denoiser: { inputs: ['noisy_actions', 'timestep', 'observation'], outputs: ['noise'] },
} as const;

export type GraphName = keyof typeof TENSORS;
export const GRAPH_NAMES = Object.keys(TENSORS) as GraphName[];

/** Checks a parsed manifest.json; throws a FacePolicyError listing every problem found. */
export function validateManifest(raw: unknown, url: string): Manifest {
  const problems: string[] = [];
  const fail = (msg: string) => problems.push(msg);
  const m = raw as Manifest;
  if (typeof raw !== 'object' || raw === null) {
    throw new FacePolicyError('manifest-invalid', `${url} is not a JSON object.`);
  }
  if (!SCHEMA_VERSIONS_READ.includes(m.schema_version)) {
    throw new FacePolicyError('manifest-invalid',
      `${url} has schema_version ${JSON.stringify(m.schema_version)}, but this app reads versions ${SCHEMA_VERSIONS_READ.join(' and ')}. ` +
      'Re-export the model with the matching training code, or update the app.');
  }
  const v1 = m.schema_version === 1;
  const num = (path: string, v: unknown, test: (x: number) => boolean, what: string) => {
    if (typeof v !== 'number' || !Number.isFinite(v) || !test(v)) fail(`${path} must be ${what} (got ${JSON.stringify(v)})`);
  };
  const posInt = (x: number) => Number.isInteger(x) && x > 0;
  num('fps', m.fps, (x) => x > 0, 'a positive number');
  num('sample_rate', m.sample_rate, posInt, 'a positive integer');
  num('vertex_count', m.vertex_count, posInt, 'a positive integer');
  const w = m.windows ?? ({} as Manifest['windows']);
  for (const k of ['horizon', 'n_obs', 'n_act', 'audio_left', 'audio_right', 'audio_window'] as const) {
    num(`windows.${k}`, w[k], (x) => Number.isInteger(x) && x >= 0, 'a non-negative integer');
  }
  if (problems.length === 0) {
    if (w.n_obs < 1 || w.n_act < 1 || w.n_obs - 1 + w.n_act > w.horizon) {
      fail(`windows: n_obs=${w.n_obs}, n_act=${w.n_act} do not fit horizon ${w.horizon} (need n_obs - 1 + n_act <= horizon)`);
    }
    const slice = w.executed_slice;
    if (!Array.isArray(slice) || slice[0] !== w.n_obs - 1 || slice[1] !== w.n_obs - 1 + w.n_act) {
      fail(`windows.executed_slice is ${JSON.stringify(slice)}; this runtime executes [n_obs - 1, n_obs - 1 + n_act] = [${w.n_obs - 1}, ${w.n_obs - 1 + w.n_act}]`);
    }
    const windows = new StreamWindows(m);
    const expected = windows.expectedAudioWindow;
    if (w.audio_window !== expected) fail(`windows.audio_window is ${w.audio_window}, but audio_left + ceil(horizon * sample_rate / fps) + audio_right = ${expected}`);
    const lookahead = windows.lookaheadSamples;
    if (v1) w.lookahead_samples = lookahead;
    else if (w.lookahead_samples !== lookahead) {
      fail(`windows.lookahead_samples is ${JSON.stringify(w.lookahead_samples)}, but audio_window - audio_left - floor(n_obs * sample_rate / fps) = ${lookahead}`);
    }
  }
  const a = m.actions ?? ({} as Manifest['actions']);
  num('actions.eps', a.eps, (x) => x > 0, 'positive');
  num('actions.beta', a.beta, (x) => x > 0, 'positive');
  num('actions.leak', a.leak, (x) => x >= 0 && x < 1, 'in [0, 1)');
  // Version 1 named the step count default_steps.
  if (v1 && m.scheduler) m.scheduler.ddim_steps = (m.scheduler as { default_steps?: number }).default_steps as number;
  validateScheduler(m.scheduler, fail);
  validateGraphs(m, fail);
  const t = m.template;
  if (!t || typeof t.file !== 'string' || typeof t.mesh !== 'string') fail('template must name a file and a mesh');
  for (const region of ['lip', 'upper_face'] as const) {
    const r = m.regions?.[region];
    if (!Array.isArray(r) || r.length === 0 || r.some((i) => !Number.isInteger(i) || i < 0 || i >= m.vertex_count)) {
      fail(`regions.${region} must be a non-empty list of vertex indices below vertex_count`);
    }
  }
  // Every file the manifest names must lie inside the model folder (src/core/model-paths.ts).
  const paths: [string, unknown][] = [
    ...GRAPH_NAMES.filter((g) => m.graphs?.[g]).map((g): [string, unknown] => [`graphs.${g}.file`, m.graphs[g].file]),
    ['template.file', t?.file],
    ...(m.golden !== undefined ? [['golden.file', m.golden?.file] as [string, unknown]] : []),
  ];
  if (typeof m.files === 'object' && m.files !== null) for (const f of Object.keys(m.files)) paths.push([`files key`, f]);
  for (const [field, value] of paths) {
    const p = modelPathProblem(value);
    if (p) fail(`${field} is ${JSON.stringify(value)}, which ${p}: a model folder's files must be plain relative paths inside the folder`);
  }
  const hex = (x: unknown) => typeof x === 'string' && /^[0-9a-f]{64}$/.test(x);
  if (typeof m.files !== 'object' || m.files === null) fail('files (sha256 of every file) is missing');
  else {
    const needed = GRAPH_NAMES.map((g) => m.graphs?.[g]?.file).filter((f): f is string => typeof f === 'string');
    for (const f of needed) {
      if (!hex(m.files[f])) fail(`files has no sha256 for ${f}`);
    }
    if (t && typeof t.file === 'string') {
      // The template's hash is required: template.sha256, or files[template.file].
      if (t.sha256 !== undefined && !hex(t.sha256)) fail(`template.sha256 is ${JSON.stringify(t.sha256)}, not a sha256 (64 hex digits)`);
      else if (!hex(t.sha256) && !hex(m.files[t.file])) fail(`the template ${t.file} has no sha256 (template.sha256 or files["${t.file}"]): every file is checked before use`);
      if (hex(t.sha256) && m.files[t.file] !== undefined && t.sha256 !== m.files[t.file]) fail('template.sha256 disagrees with files[template.file]');
    }
  }
  if (problems.length) {
    throw new FacePolicyError('manifest-invalid',
      `${url} is not a valid model manifest:\n- ${problems.join('\n- ')}\nRe-export the model (facepolicy export).`);
  }
  return m;
}

function validateScheduler(s: Manifest['scheduler'] | undefined, fail: (m: string) => void): void {
  if (!s) return void fail('scheduler is missing');
  if (s.type !== 'ddim' || s.prediction !== 'epsilon' || s.eta !== 0) {
    fail(`scheduler must be deterministic DDIM with epsilon prediction (got type=${s.type}, prediction=${s.prediction}, eta=${s.eta})`);
  }
  const T = s.train_timesteps;
  if (!Number.isInteger(T) || T < 1) return void fail('scheduler.train_timesteps must be a positive integer');
  const acp = s.alphas_cumprod;
  if (!Array.isArray(acp) || acp.length !== T || acp.some((x) => !(x > 0 && x <= 1))) {
    fail(`scheduler.alphas_cumprod must hold ${T} values in (0, 1]`);
  }
  if (!(s.final_alphas_cumprod > 0 && s.final_alphas_cumprod <= 1)) fail('scheduler.final_alphas_cumprod must be in (0, 1]');
  // The table is what runs (contract: "read the list"); it must at least be a DDIM schedule:
  // K distinct timesteps, descending from T - 1.
  const table = s.timesteps ?? {};
  for (const [k, ts] of Object.entries(table)) {
    const ok = Number.isInteger(Number(k)) && Array.isArray(ts) && ts.length === Number(k) && ts[0] === T - 1 &&
      ts.every((t, i) => Number.isInteger(t) && t >= 0 && t < T && (i === 0 || t < ts[i - 1]));
    if (!ok) {
      fail(`scheduler.timesteps[${k}] is ${JSON.stringify(ts)}: not ${k} descending timesteps starting at ${T - 1}`);
      break;
    }
  }
  if (!(String(s.ddim_steps) in table)) fail(`scheduler.ddim_steps ${s.ddim_steps} is not among the listed step counts`);
  const scale = s.initial_noise_scale;
  if (scale !== undefined && !(typeof scale === 'number' && scale > 0 && scale <= 1)) {
    fail(`scheduler.initial_noise_scale must be a number in (0, 1], got ${JSON.stringify(scale)}`);
  }
}

function validateGraphs(m: Manifest, fail: (msg: string) => void): void {
  if (!m.graphs) return void fail('graphs is missing');
  const { horizon: H, n_obs, audio_window: W } = m.windows ?? ({} as Manifest['windows']);
  const V = m.vertex_count;
  const A = m.graphs.audio_encoder?.outputs?.[0]?.shape?.[2];
  const O = m.graphs.perception?.outputs?.[0]?.shape?.[2];
  const expected: Record<GraphName, Record<string, (number | string)[]>> = {
    audio_encoder: { audio: ['batch', W], audio_features: ['batch', H, A ?? '?'] },
    perception: { states: ['batch', n_obs, V, 3], audio_features: ['batch', H, A ?? '?'], observation: ['batch', H, O ?? '?'] },
    denoiser: { noisy_actions: ['batch', H, 3 * V], timestep: ['batch'], observation: ['batch', H, O ?? '?'], noise: ['batch', H, 3 * V] },
  };
  for (const g of GRAPH_NAMES) {
    const spec = m.graphs[g];
    if (!spec || typeof spec.file !== 'string') { fail(`graphs.${g} is missing or names no file`); continue; }
    for (const side of ['inputs', 'outputs'] as const) {
      const names = (spec[side] ?? []).map((t) => t.name);
      for (const name of TENSORS[g][side]) {
        const t = spec[side]?.find((x) => x.name === name);
        if (!t) { fail(`graphs.${g}.${side} lacks "${name}" (has ${names.join(', ') || 'none'})`); continue; }
        const want = expected[g][name];
        const shapeOk = Array.isArray(t.shape) && t.shape.length === want.length &&
          t.shape.every((d, i) => i === 0 ? typeof d === 'string' || d === 1 : d === want[i] && typeof d === 'number');
        if (!shapeOk) fail(`graphs.${g} ${name} has shape ${JSON.stringify(t.shape)}, expected ${JSON.stringify(want)}`);
        const dtype = name === 'timestep' ? 'int64' : 'float32';
        if (t.dtype !== dtype) fail(`graphs.${g} ${name} has dtype ${t.dtype}, expected ${dtype}`);
      }
    }
  }
}

/** The template's sha256 (template.sha256, else files[template.file]; validateManifest requires one). */
export function templateSha256(m: Manifest): string {
  return m.template.sha256 ?? m.files[m.template.file];
}

/** The DDIM step counts this model supports, ascending. */
export function supportedSteps(m: Manifest): number[] {
  return Object.keys(m.scheduler.timesteps).map(Number).sort((x, y) => x - y);
}
