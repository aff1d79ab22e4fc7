import { FacePolicyError } from './errors';
import { modelPathProblem } from './model-paths';
import { StreamWindows } from './windows';

/**
 * The model contract (docs/model-contract.md), as the browser reads it. Everything the runtime
 * knows about a model comes from here; `validateManifest` refuses anything inconsistent before a
 * single graph is loaded, so a bad export fails with a message instead of a garbled face.
 * Versions 1 to 4 are read; the result always has version 2's fields (`scheduler.ddim_steps`,
 * `windows.lookahead_samples`), version 3's optional closure guidance and version 4's optional
 * articulation gain when the model has them. The `config` block is provenance only: nothing here
 * reads it.
 */
export const SCHEMA_VERSIONS_READ = [1, 2, 3, 4];

/** The first schema version that may carry closure guidance (contract section 6a). */
export const CLOSURE_SCHEMA_VERSION = 3;

/** The first schema version that may carry an articulation gain (contract section 6b). */
export const ARTICULATION_SCHEMA_VERSION = 4;

/** The largest articulation gain a manifest or a page may ask for (contract section 6b). */
export const MAX_ARTICULATION_GAIN = 4;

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
  graphs: { audio_encoder: GraphSpec; perception: GraphSpec; denoiser: GraphSpec; closure?: GraphSpec };
  /** Closure guidance (schema 3, optional): present exactly when `graphs.closure` is. */
  closure?: ClosureSpec;
  /** Articulation gain (schema 4, optional): the emitted frames' mouth motion scaled up. */
  articulation?: ArticulationSpec;
  template: { file: string; mesh: string; sha256?: string };
  regions: { lip: number[]; upper_face: number[] };
  golden?: { file: string };
  files: Record<string, string>;
}

/**
 * The closure detector and the sealed-lips pose of contract section 6a. After each step's frames
 * are accumulated, frame j is pulled toward the pose by g = clamp((p - from) / (to - from), 0, 1)
 * times each vertex's weight, p being the detector's probability for that frame's horizon row.
 */
export interface ClosureSpec {
  graph: 'closure';
  /** Per vertex the sealed position (x, y, z, metres) and a weight in [0, 1]: [vertex_count, 4] float32. */
  pose: { file: string; dtype: 'float32'; shape: [number, number] };
  from: number;
  to: number;
  /** Provenance: which viseme class the detector hears, how the pose and weights were made. */
  viseme?: string;
  method?: string;
}

/**
 * The articulation gain of contract section 6b. The history keeps the loop's frames x; what is
 * emitted is y_v = x_v + k d, d = x_v - template_v, k = (G - 1) w_v (1 - d0 / |d|) where
 * |d| > d0, else 0: large mouth motion is scaled by about G, small motion left as it is.
 */
export interface ArticulationSpec {
  /** G, 0 < G <= 4 (1: no change). */
  gain: number;
  /** d0 >= 0, metres: displacements from the template up to d0 are not scaled. */
  dead_zone: number;
  /** Per vertex a weight in [0, 1]: [vertex_count] float32. */
  weights: { file: string; dtype: 'float32'; shape: [number] };
  /** Provenance: how G, d0 and the weights were chosen. */
  method?: string;
}

/**
 * Why `g` cannot be an articulation gain (a finite number with 0 < G <= 4), or undefined when it
 * can: one rule for the manifest, the loop and the page's setting.
 */
export function articulationGainProblem(g: unknown): string | undefined {
  if (typeof g === 'number' && Number.isFinite(g) && g > 0 && g <= MAX_ARTICULATION_GAIN) return undefined;
  return `the articulation gain must be a finite number with 0 < gain <= ${MAX_ARTICULATION_GAIN} (1: off), not ${typeof g === 'number' ? String(g) : JSON.stringify(g)}`;
}

/** The tensor names the streaming loop feeds and reads (fixed by the contract, not the model). */
export const TENSORS = {
  audio_encoder: { inputs: ['audio'], outputs: ['audio_features'] },
  perception: { inputs: ['states', 'audio_features'], outputs: ['observation'] },
  denoiser: { inputs: ['noisy_actions', 'timestep', 'observation'], outputs: ['noise'] },
} as const;

/** The optional closure detector's tensors (schema 3). */
export const CLOSURE_TENSORS = { inputs: ['audio_features'], outputs: ['closure'] } as const;

/** The graphs every model has. */
export type GraphName = keyof typeof TENSORS;
export const GRAPH_NAMES = Object.keys(TENSORS) as GraphName[];
/** Every graph a model may have: the three, and the closure detector of a guided model. */
export type AnyGraphName = GraphName | 'closure';

/** The tensors of every graph a model may have. */
export const GRAPH_TENSORS: Record<AnyGraphName, { inputs: readonly string[]; outputs: readonly string[] }> = { ...TENSORS, closure: CLOSURE_TENSORS };

/** The graphs of one model, in load order: the three, then `closure` when the model has it. */
export function modelGraphNames(m: Manifest): AnyGraphName[] {
  return m.graphs.closure ? [...GRAPH_NAMES, 'closure'] : [...GRAPH_NAMES];
}

/** One file a model needs before it runs: which field names it, its sha256, and what it is. */
export interface ModelFile {
  /** A graph's name, `template`, `closure_pose`, or `articulation_weights`. */
  key: AnyGraphName | 'template' | 'closure_pose' | 'articulation_weights';
  /** The manifest field that names the file (for error messages). */
  field: string;
  file: string;
  sha256: string;
  /** Graph files get the graph size limit, the others the plain file limit. */
  graph: boolean;
}

/**
 * Every file a validated manifest's model needs at load time (not the golden vectors): the
 * graphs, the template, a guided model's closure.onnx and closure.bin, and the articulation
 * weights (articulation.bin) of a model with a gain. The loader fetches
 * and hash-checks exactly these, and keeps exactly these in Cache Storage.
 */
export function modelFiles(m: Manifest): ModelFile[] {
  const out: ModelFile[] = modelGraphNames(m).map((g) => {
    const file = m.graphs[g]!.file;
    return { key: g, field: `graphs.${g}.file`, file, sha256: m.files[file], graph: true };
  });
  out.push({ key: 'template', field: 'template.file', file: m.template.file, sha256: templateSha256(m), graph: false });
  if (m.closure) out.push({ key: 'closure_pose', field: 'closure.pose.file', file: m.closure.pose.file, sha256: m.files[m.closure.pose.file], graph: false });
  if (m.articulation) {
    const file = m.articulation.weights.file;
    out.push({ key: 'articulation_weights', field: 'articulation.weights.file', file, sha256: m.files[file], graph: false });
  }
  return out;
}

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
      `${url} has schema_version ${JSON.stringify(m.schema_version)}, but this app reads versions ${SCHEMA_VERSIONS_READ.slice(0, -1).join(', ')} and ${SCHEMA_VERSIONS_READ[SCHEMA_VERSIONS_READ.length - 1]}. ` +
      'Re-export the model with the matching training code, or update the app.');
  }
  const v1 = m.schema_version === 1;
  // Guidance is schema 3's: an older manifest runs unguided whatever it carries (as the Python
  // reader does), so its closure fields are dropped before anything reads or fetches them.
  if (m.schema_version < CLOSURE_SCHEMA_VERSION) {
    delete m.closure;
    if (isObject(m.graphs)) delete m.graphs.closure;
  }
  // Likewise the gain is schema 4's: an older manifest's frames are emitted as the loop made them.
  if (m.schema_version < ARTICULATION_SCHEMA_VERSION) delete m.articulation;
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
  validateClosure(m, fail);
  validateArticulation(m, fail);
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
    ...ALL_GRAPHS.filter((g) => m.graphs?.[g]).map((g): [string, unknown] => [`graphs.${g}.file`, m.graphs[g]!.file]),
    ['template.file', t?.file],
    ...(isObject(m.closure) && isObject(m.closure.pose) ? [['closure.pose.file', m.closure.pose.file] as [string, unknown]] : []),
    ...(articulationFile(m) !== undefined ? [['articulation.weights.file', articulationFile(m)] as [string, unknown]] : []),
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
    const needed = [...ALL_GRAPHS.map((g) => m.graphs?.[g]?.file), isObject(m.closure) ? m.closure.pose?.file : undefined, articulationFile(m)]
      .filter((f): f is string => typeof f === 'string');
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
  const expected: Record<AnyGraphName, Record<string, (number | string)[]>> = {
    audio_encoder: { audio: ['batch', W], audio_features: ['batch', H, A ?? '?'] },
    perception: { states: ['batch', n_obs, V, 3], audio_features: ['batch', H, A ?? '?'], observation: ['batch', H, O ?? '?'] },
    denoiser: { noisy_actions: ['batch', H, 3 * V], timestep: ['batch'], observation: ['batch', H, O ?? '?'], noise: ['batch', H, 3 * V] },
    // The detector reads the audio encoder's features and gives one probability per horizon row.
    closure: { audio_features: ['batch', H, A ?? '?'], closure: ['batch', H] },
  };
  // The closure detector is optional: checked when the manifest has it (validateClosure pairs it with its block).
  for (const g of m.graphs.closure === undefined ? GRAPH_NAMES : ALL_GRAPHS) {
    const spec = m.graphs[g];
    if (!isObject(spec) || typeof spec.file !== 'string') { fail(`graphs.${g} is missing or names no file`); continue; }
    for (const side of ['inputs', 'outputs'] as const) {
      const names = (Array.isArray(spec[side]) ? spec[side] : []).map((t) => t?.name);
      for (const name of GRAPH_TENSORS[g][side]) {
        const t = names.includes(name) ? spec[side].find((x) => x?.name === name) : undefined;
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

/**
 * Closure guidance (contract section 6a): the detector graph and the `closure` block come
 * together, with a [vertex_count, 4] float32 pose and 0 <= from < to <= 1 (older schemas have
 * none: validateManifest drops the fields first).
 * A half-present guidance would draw frames that match neither the guided nor the plain loop.
 */
function validateClosure(m: Manifest, fail: (msg: string) => void): void {
  const graph = m.graphs?.closure, c = m.closure as unknown;
  if (graph === undefined && c === undefined) return;
  if (c === undefined) return void fail('graphs.closure is present but the closure block is missing: a guided model has both (contract section 6a)');
  if (graph === undefined) fail('closure is present but graphs.closure is missing: a guided model has both (contract section 6a)');
  if (!isObject(c)) return void fail(`closure must be an object {graph, pose, from, to} (got ${JSON.stringify(c)})`);
  if (c.graph !== 'closure') fail(`closure.graph is ${JSON.stringify(c.graph)}, expected "closure"`);
  const pose = c.pose;
  if (!isObject(pose)) fail(`closure.pose must be {file, dtype, shape} (got ${JSON.stringify(pose)})`);
  else {
    if (typeof pose.file !== 'string') fail(`closure.pose.file must name a file (got ${JSON.stringify(pose.file)})`);
    if (pose.dtype !== 'float32') fail(`closure.pose.dtype is ${JSON.stringify(pose.dtype)}, expected "float32"`);
    const V = m.vertex_count, shape = pose.shape;
    if (!Array.isArray(shape) || shape.length !== 2 || shape[0] !== V || shape[1] !== 4) {
      fail(`closure.pose.shape is ${JSON.stringify(shape)}, expected [${V}, 4] (vertex_count rows of sealed x, y, z and weight)`);
    }
  }
  const finite = (x: unknown): x is number => typeof x === 'number' && Number.isFinite(x);
  if (!finite(c.from)) fail(`closure.from must be a finite number (got ${JSON.stringify(c.from)})`);
  if (!finite(c.to)) fail(`closure.to must be a finite number (got ${JSON.stringify(c.to)})`);
  if (finite(c.from) && finite(c.to) && !(c.from >= 0 && c.from < c.to && c.to <= 1)) {
    fail(`closure.from ${c.from} and closure.to ${c.to} must satisfy 0 <= from < to <= 1`);
  }
}

/**
 * The articulation gain (contract section 6b): an object with 0 < gain <= 4, dead_zone >= 0
 * (metres) and [vertex_count] float32 weights (older schemas have none: validateManifest drops
 * the block first).
 */
function validateArticulation(m: Manifest, fail: (msg: string) => void): void {
  const a = m.articulation as unknown;
  if (a === undefined) return;
  if (!isObject(a)) return void fail(`articulation must be an object {gain, dead_zone, weights} (got ${JSON.stringify(a)})`);
  const finite = (x: unknown): x is number => typeof x === 'number' && Number.isFinite(x);
  if (articulationGainProblem(a.gain)) {
    fail(`articulation.gain must be a finite number with 0 < gain <= ${MAX_ARTICULATION_GAIN} (got ${JSON.stringify(a.gain)})`);
  }
  if (!finite(a.dead_zone) || !(a.dead_zone >= 0)) fail(`articulation.dead_zone must be a finite number >= 0, in metres (got ${JSON.stringify(a.dead_zone)})`);
  const w = a.weights;
  if (!isObject(w)) return void fail(`articulation.weights must be {file, dtype, shape} (got ${JSON.stringify(w)})`);
  if (typeof w.file !== 'string') fail(`articulation.weights.file must name a file (got ${JSON.stringify(w.file)})`);
  if (w.dtype !== 'float32') fail(`articulation.weights.dtype is ${JSON.stringify(w.dtype)}, expected "float32"`);
  const V = m.vertex_count, shape = w.shape;
  if (!Array.isArray(shape) || shape.length !== 1 || shape[0] !== V) {
    fail(`articulation.weights.shape is ${JSON.stringify(shape)}, expected [${V}] (one weight per vertex)`);
  }
}

/** The articulation weights' file name when the manifest's block names one (before validation). */
function articulationFile(m: Manifest): string | undefined {
  const a = m.articulation as unknown;
  return isObject(a) && isObject(a.weights) && typeof a.weights.file === 'string' ? a.weights.file : undefined;
}

const ALL_GRAPHS: AnyGraphName[] = [...GRAPH_NAMES, 'closure'];

function isObject(x: unknown): x is Record<string, unknown> {
  return typeof x === 'object' && x !== null && !Array.isArray(x);
}

/**
 * A guided model's closure.bin as the loop uses it: vertex_count rows of sealed x, y, z and a
 * weight, float32 little-endian. Refused, naming the file, when its size is not V * 4 * 4 bytes or
 * a value is not finite or a weight lies outside [0, 1] (the bytes passed their sha256 check, so
 * the export itself is broken).
 */
export function readClosurePose(m: Manifest, bytes: ArrayBuffer, url: string): Float32Array {
  const V = m.vertex_count;
  if (bytes.byteLength !== V * 16) {
    throw new FacePolicyError('model-load-failed',
      `${url} is ${bytes.byteLength} bytes, but closure.pose needs ${V * 16} (${V} vertices x 4 float32: sealed x, y, z and weight). Re-export the model.`);
  }
  const pose = new Float32Array(bytes.slice(0));
  for (let v = 0; v < V; v++) {
    const w = pose[4 * v + 3];
    if (!(Number.isFinite(pose[4 * v]) && Number.isFinite(pose[4 * v + 1]) && Number.isFinite(pose[4 * v + 2]) && w >= 0 && w <= 1)) {
      throw new FacePolicyError('model-load-failed',
        `${url}: vertex ${v} has a non-finite position or a weight outside [0, 1] (${Array.from(pose.subarray(4 * v, 4 * v + 4)).join(', ')}). Re-export the model.`);
    }
  }
  return pose;
}

/**
 * The articulation weights (articulation.bin) of a model with a gain: V float32 little-endian,
 * each in [0, 1]. Refused, naming the file, when its size is not V * 4 bytes or a weight is not
 * finite or lies outside [0, 1] (the bytes passed their sha256 check, so the export is broken).
 */
export function readArticulationWeights(bytes: ArrayBuffer, vertexCount: number, url: string): Float32Array {
  if (bytes.byteLength !== vertexCount * 4) {
    throw new FacePolicyError('model-load-failed',
      `${url} is ${bytes.byteLength} bytes, but articulation.weights needs ${vertexCount * 4} (${vertexCount} vertices x 1 float32 weight). Re-export the model.`);
  }
  const weights = new Float32Array(bytes.slice(0));
  for (let v = 0; v < vertexCount; v++) {
    const w = weights[v];
    if (!(w >= 0 && w <= 1)) {
      throw new FacePolicyError('model-load-failed',
        `${url}: vertex ${v} has the articulation weight ${w}, which is not a number in [0, 1]. Re-export the model.`);
    }
  }
  return weights;
}

/** The template's sha256 (template.sha256, else files[template.file]; validateManifest requires one). */
export function templateSha256(m: Manifest): string {
  return m.template.sha256 ?? m.files[m.template.file];
}

/** The DDIM step counts this model supports, ascending. */
export function supportedSteps(m: Manifest): number[] {
  return Object.keys(m.scheduler.timesteps).map(Number).sort((x, y) => x - y);
}
