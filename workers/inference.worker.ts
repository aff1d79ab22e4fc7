/**
 * The inference worker: owns onnxruntime-web and the streaming policy loop. WebGPU first, WASM
 * (SIMD, threads when the page is cross-origin isolated) as the fallback, also when WebGPU fails
 * later: the face's state lives in the PolicyStream, not in the sessions, so a switch loses nothing.
 */
import { FacePolicyError, toFacePolicyError } from '../src/core/errors';
import { articulationGainProblem, type Manifest } from '../src/core/manifest';
import { AudioStream, gaussianNoise, PolicyStream } from '../src/core/policy';
import type { BackendInfo, FromWorker, GoldenStream, SelfTestResult, ToWorker } from '../src/core/protocol';
import { chooseWasmThreads, type ThreadChoice } from '../src/core/threads';
import { GraphClock } from './graph-clock';
import { OrtGraphs, type GraphBuffers, type Ort } from './ort-graphs';

interface WorkerScope {
  name: string;
  crossOriginIsolated: boolean;
  navigator: Navigator;
  onmessage: ((e: MessageEvent<ToWorker>) => void) | null;
  postMessage(msg: FromWorker, transfer?: Transferable[]): void;
}
const scope = self as unknown as WorkerScope;

// With threads, onnxruntime-web starts its pthread workers from this same module; those must be
// left to Emscripten's own message handling, or they wait forever for a reply we never send.
if (!scope.name?.startsWith('em-pthread')) {
  scope.onmessage = (e) => void handle(e.data);
}

type InitMessage = Extract<ToWorker, { type: 'init' }>;

let manifest: Manifest | undefined;
let buffers: GraphBuffers | undefined;
let template: Float32Array | undefined;
let closurePose: Float32Array | undefined;
let articulationWeights: Float32Array | undefined;
let graphs: OrtGraphs | undefined;
let info: BackendInfo | undefined;
let wasmThreads: ThreadChoice = { threads: 1, reason: '1 thread' };
let gpuDevice: GPUDevice | undefined;
let gpuLost: string | undefined;

interface Stream {
  id: number; loop: PolicyStream; audio: AudioStream; ended: boolean;
  /** The step's audio window, reused step after step. */
  window: Float32Array<ArrayBuffer>;
}
/** Every open stream (several faces share this worker and its sessions), in turn order. */
const streams = new Map<number, Stream>();
let busy = false;
/** Prefix URL of onnxruntime-web's .mjs/.wasm files, when they are not next to this worker. */
let wasmPaths: string | undefined;

const post = (msg: FromWorker, transfer: Transferable[] = []) => scope.postMessage(msg, transfer);

async function handle(msg: ToWorker): Promise<void> {
  try {
    switch (msg.type) {
      case 'init':
        await init(msg);
        break;
      case 'start': {
        if (!manifest || !graphs || !template) throw new FacePolicyError('model-load-failed', 'start before the model was loaded');
        const loop = new PolicyStream(manifest, template, graphs, gaussianNoise(msg.seed), { closurePose, articulationWeights });
        loop.ddimSteps = msg.ddimSteps;
        streams.set(msg.stream, { id: msg.stream, loop, audio: new AudioStream(), ended: false, window: new Float32Array(loop.audioWindow) });
        break;
      }
      case 'audio': {
        const s = streams.get(msg.stream);
        if (s) { s.audio.append(msg.samples); void pump(); }
        break;
      }
      case 'end': {
        const s = streams.get(msg.stream);
        if (s) { s.ended = true; void pump(); }
        break;
      }
      case 'stop':
        streams.delete(msg.stream);
        break;
      case 'config':
        if (msg.ddimSteps !== undefined && !manifest?.scheduler.timesteps[String(msg.ddimSteps)]) {
          throw new FacePolicyError('inference-failed', `this model supports DDIM step counts ${Object.keys(manifest?.scheduler.timesteps ?? {}).join(', ')}, not ${msg.ddimSteps}`);
        }
        if (msg.articulationGain !== undefined && articulationGainProblem(msg.articulationGain)) {
          throw new FacePolicyError('inference-failed', articulationGainProblem(msg.articulationGain)!);
        }
        for (const s of streams.values()) {
          if (msg.stream !== undefined && s.id !== msg.stream) continue;
          if (msg.ddimSteps !== undefined) s.loop.ddimSteps = msg.ddimSteps;
          // Kept false on a model without guidance, so the loop's flag says what its steps do.
          if (msg.closureGuidance !== undefined) s.loop.closureGuidance = msg.closureGuidance && s.loop.hasClosureGuidance;
          // Ignored by a loop without a gain (it stays 1, so the loop's value says what its steps do).
          if (msg.articulationGain !== undefined) s.loop.articulationGain = msg.articulationGain;
        }
        break;
      case 'selftest':
        try {
          post({ type: 'selftest', id: msg.id, result: await exclusive(() => selfTest(msg.golden)) });
        } catch (e) {
          post({ type: 'selftest', id: msg.id, result: { passed: false, error: (e as Error).message, maxError: NaN, tolerance: msg.golden.tolerance, backend: info!, ms: 0 } });
        }
        break;
      case 'lose-gpu-device':
        gpuDevice?.destroy();
        break;
      case 'ping':
        post({ type: 'pong' });
        break;
      case 'test-crash':
        if (msg.how === 'throw') setTimeout(() => { throw new Error('test crash: an uncaught error in the worker'); });
        else if (msg.how === 'close') (self as unknown as { close(): void }).close();
        else for (const t0 = Date.now(); Date.now() - t0 < 3_600_000;) { /* hang */ }
        break;
    }
  } catch (e) {
    const err = toFacePolicyError(e, 'inference-failed', 'The inference worker failed');
    post({ type: 'error', code: err.code, message: err.message, fatal: msg.type === 'init' });
  }
}

async function init(msg: InitMessage): Promise<void> {
  manifest = msg.manifest;
  buffers = msg.graphs;
  template = msg.template;
  closurePose = msg.closurePose;
  articulationWeights = msg.articulationWeights;
  // A guided model without its detector or pose would draw frames of neither loop: refused here, not mid-stream.
  if (manifest.closure && (!closurePose || !buffers.closure)) {
    throw new FacePolicyError('model-load-failed',
      `${manifest.name} has closure guidance, but the worker got no ${!buffers.closure ? manifest.graphs.closure?.file ?? 'closure graph' : manifest.closure.pose.file}: the page must send the loaded model's closure graph and pose`);
  }
  if (manifest.articulation && !articulationWeights) {
    throw new FacePolicyError('model-load-failed',
      `${manifest.name} has an articulation gain, but the worker got no ${manifest.articulation.weights.file}: the page must send the loaded model's articulation weights`);
  }
  wasmPaths = msg.wasmPaths;
  wasmThreads = chooseWasmThreads({ requested: msg.threads, cores: msg.cores || scope.navigator.hardwareConcurrency || 1, crossOriginIsolated: scope.crossOriginIsolated });
  let reason: string | undefined;
  if (msg.backend !== 'wasm') {
    try {
      graphs = await createWebGpu(); // sets `info`, with the adapter's name
    } catch (e) {
      reason = (e as Error).message;
    }
  } else {
    reason = 'WASM was requested';
  }
  if (!graphs) {
    graphs = await createWasm();
    info = wasmInfo(reason);
  }
  post({ type: 'ready', info: info! });
}

async function createWebGpu(): Promise<OrtGraphs> {
  const gpu = scope.navigator.gpu;
  if (!gpu) throw new Error('this browser has no WebGPU');
  const adapter = await gpu.requestAdapter({ powerPreference: 'high-performance' });
  if (!adapter) throw new Error('no WebGPU adapter is available');
  const ort = (await import('onnxruntime-web/webgpu')) as unknown as Ort;
  ort.env.logLevel = 'error';
  if (wasmPaths) ort.env.wasm.wasmPaths = wasmPaths;
  ort.env.wasm.numThreads = 1;
  const device = await adapter.requestDevice({
    requiredLimits: {
      maxBufferSize: adapter.limits.maxBufferSize,
      maxStorageBufferBindingSize: adapter.limits.maxStorageBufferBindingSize,
      maxComputeWorkgroupStorageSize: adapter.limits.maxComputeWorkgroupStorageSize,
    },
  });
  ort.env.webgpu.device = device;
  gpuDevice = device;
  gpuLost = undefined;
  void device.lost.then((l) => { if (gpuDevice === device) gpuLost = `the WebGPU device was lost (${l.reason}${l.message ? `: ${l.message}` : ''})`; });
  const g = await OrtGraphs.create(ort, manifest!, buffers!, 'webgpu');
  try {
    await warmUp(g); // the first run compiles shaders: failures show up here, not mid-stream
  } catch (e) {
    await g.release();
    gpuDevice = undefined;
    device.destroy();
    throw new Error(`WebGPU failed its first run: ${(e as Error).message}`);
  }
  const ai = adapter.info;
  info = { backend: 'webgpu', threads: 1, threadsReason: 'WebGPU runs the graphs (onnxruntime-web\'s WebAssembly part on 1 thread)', adapter: ai ? [ai.vendor, ai.architecture, ai.description].filter(Boolean).join(' ') : undefined };
  return g;
}

async function createWasm(): Promise<OrtGraphs> {
  const ort = (await import('onnxruntime-web/wasm')) as unknown as Ort;
  ort.env.logLevel = 'error';
  if (wasmPaths) ort.env.wasm.wasmPaths = wasmPaths;
  ort.env.wasm.numThreads = wasmThreads.threads;
  ort.env.wasm.simd = true;
  const g = await OrtGraphs.create(ort, manifest!, buffers!, 'wasm', wasmThreads.threads > 1 ? STOP_SPINNING : undefined);
  await warmUp(g);
  return g;
}

/**
 * With threads, ORT's pool threads spin after each run waiting for more work; between graph calls
 * (the step's JavaScript, and the ~0.1-0.25 s the stream waits for audio) that spinning takes the
 * core the page renders on. Stopped after every run; the next run wakes them.
 */
const STOP_SPINNING = { session: { force_spinning_stop: '1' } };

function wasmInfo(fallbackReason?: string): BackendInfo {
  return { backend: 'wasm', threads: wasmThreads.threads, threadsReason: wasmThreads.reason, fallbackReason };
}

async function warmUp(g: OrtGraphs): Promise<void> {
  const m = manifest!;
  const feats = await g.encodeAudio(new Float32Array(m.windows.audio_window));
  const states = new Float32Array(m.windows.n_obs * template!.length);
  for (let k = 0; k < m.windows.n_obs; k++) states.set(template!, k * template!.length);
  const obs = await g.observe(states, feats);
  await g.predictNoise(new Float32Array(m.windows.horizon * template!.length), m.scheduler.train_timesteps - 1, obs);
  if (g.closure) await g.closure(feats);
}

/** Drops WebGPU for WASM in the middle of a stream; the PolicyStream keeps the face's state. */
async function fallBackToWasm(reason: string): Promise<void> {
  const old = graphs;
  graphs = await createWasm();
  info = wasmInfo(reason);
  for (const s of streams.values()) s.loop.graphs = graphs;
  gpuDevice = undefined;
  gpuLost = undefined;
  void old?.release();
  post({ type: 'backend', info });
}

/** Sessions run one call at a time: the stream's steps and a self-test take turns. */
let lock: Promise<unknown> = Promise.resolve();
function exclusive<T>(fn: () => Promise<T>): Promise<T> {
  const run = lock.then(fn, fn);
  lock = run.catch(() => {});
  return run;
}

async function selfTest(g: GoldenStream): Promise<SelfTestResult> {
  const t0 = performance.now();
  const run = async () => {
    const loop = new PolicyStream(manifest!, template!, graphs!, (k) => g.noises[k], { closurePose, articulationWeights });
    loop.ddimSteps = g.ddimSteps;
    loop.initialNoiseScale = g.initialNoiseScale;
    const audio = new AudioStream();
    audio.append(g.audio);
    let maxError = 0;
    const size = template!.length;
    for (let k = 0; k < size; k++) maxError = Math.max(maxError, Math.abs(template![k] - g.frames[k]));
    while (loop.c < g.nFrames - 1) {
      const first = loop.c + 1;
      const frames = await loop.step(audio.window(loop.windows.audioWindowStart(loop.c), loop.audioWindow));
      for (let n = 0; n < loop.nAct && first + n < g.nFrames; n++) {
        for (let k = 0; k < size; k++) {
          maxError = Math.max(maxError, Math.abs(frames[n * size + k] - g.frames[(first + n) * size + k]));
        }
      }
    }
    return maxError;
  };
  let maxError: number;
  try {
    maxError = await run();
  } catch (e) {
    if (info?.backend !== 'webgpu') throw e;
    await fallBackToWasm(`WebGPU failed while running: ${(e as Error).message}`);
    maxError = await run();
  }
  return { passed: maxError <= g.tolerance, maxError, tolerance: g.tolerance, backend: info!, ms: performance.now() - t0 };
}

/**
 * Runs every policy step whose audio has arrived, one at a time. Streams take turns step by
 * step on the one set of sessions, so several faces advance together.
 */
function pump(): Promise<void> {
  if (busy) return Promise.resolve();
  busy = true;
  return exclusive(pumpSteps);
}

/** The first stream, in turn order, that can run a step now; finished streams are closed on the way. */
function nextReady(): Stream | undefined {
  for (const s of [...streams.values()]) {
    const { loop, audio } = s;
    const total = s.ended ? loop.windows.frameCount(audio.received) : Infinity;
    if (audio.received >= loop.windows.samplesNeeded(loop.c) || (s.ended && loop.c < total - 1)) return s;
    if (s.ended && loop.c >= total - 1) {
      post({ type: 'done', stream: s.id, frames: total, clampedActions: loop.clampedActions });
      streams.delete(s.id);
    }
  }
  return undefined;
}

async function pumpSteps(): Promise<void> {
  try {
    for (let s = nextReady(); s; s = nextReady()) {
      // Its turn is taken: to the back of the queue.
      streams.delete(s.id);
      streams.set(s.id, s);
      try {
        await runStep(s);
      } catch (e) {
        const err = toFacePolicyError(e, 'inference-failed', 'A policy step failed');
        post({ type: 'error', code: err.code, message: err.message, stream: s.id, fatal: false });
        streams.delete(s.id);
      }
    }
    // Nothing can run now: each stream waits for audio. Its next noise is drawn meanwhile.
    for (const s of streams.values()) s.loop.drawNoiseAhead();
  } finally {
    busy = false;
  }
}

async function runStep(s: Stream): Promise<void> {
  const { loop, audio } = s;
  if (gpuLost && info?.backend === 'webgpu') await fallBackToWasm(gpuLost);
  const window = audio.window(loop.windows.audioWindowStart(loop.c), loop.audioWindow, s.window);
  const first = loop.c + 1;
  const clock = new GraphClock(loop.graphs);
  loop.graphs = clock;
  const t0 = performance.now();
  let frames: Float32Array;
  try {
    frames = await loop.step(window);
  } catch (e) {
    loop.graphs = clock.inner;
    if (info?.backend !== 'webgpu') throw e;
    // A failed step changes nothing in the loop's state: redo it on WASM.
    await fallBackToWasm(gpuLost ?? `WebGPU failed while running: ${(e as Error).message}`);
    frames = await loop.step(window);
  }
  const stepMs = performance.now() - t0;
  const parts = loop.graphs === clock ? clock.parts(stepMs) : undefined;
  if (loop.graphs === clock) loop.graphs = clock.inner;
  if (streams.get(s.id) !== s) return; // stopped meanwhile
  audio.discard(loop.windows.audioWindowStart(loop.c));
  post({
    type: 'frames', stream: s.id, first, vertices: frames, nextSamplesNeeded: loop.windows.samplesNeeded(loop.c),
    stepMs, realTimeFactor: stepMs / ((1000 * loop.nAct) / loop.windows.fps), parts,
  }, [frames.buffer]);
}
