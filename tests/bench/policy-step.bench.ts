import { existsSync, readdirSync, readFileSync } from 'node:fs';
import { basename, resolve } from 'node:path';
import { test, type BrowserContext, type Page } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { fixture, readPcm16, waitReady } from '../e2e/helpers';
import { GRAPH_NAMES, validateManifest, type GraphName, type Manifest } from '../../src/core/manifest';
import { OrtGraphs } from '../../workers/ort-graphs';
import {
  BENCH_FIXTURES, budget, f, instrument, listFromEnv, manifest, MODEL_DIR, nativeBenchmark, readSections, ROOT, stats, stepSeconds, STEP_COUNTS,
  table, writeSection, type NativeResult, type Stats,
} from './lib';
import { BENCH_DIST } from './playwright.bench.config';
import { stepTable, timeSteps, type WebRun } from './steps';

// Policy-step speed in headless Chromium: whole steps and their parts, as the inference worker
// measures them while it streams a file through the demo page (11.5 s of espeak-ng speech).
// Then the same step on native onnxruntime, the model's FLOPs, and the MatMul ceiling of both.

test.use({ launchOptions: { executablePath: '/usr/bin/chromium', args: chromiumArgs } });

/** WASM thread counts the page asks for (BENCH_THREADS="1" measures one); the worker may use fewer and says why. */
const THREADS = listFromEnv('BENCH_THREADS', [1, 2]);
/** The bars of the real-time issue for the parts of a step (WASM, one thread, default K). */
const AUDIO_ENCODER_BAR_MS = 5;
const REST_BAR_MS = 2;

test('policy step on WASM, 1 and 2 threads', async ({ page }) => {
  await instrument(page);
  const runs: WebRun[] = [];
  for (const threads of THREADS) {
    await page.goto(`/?backend=wasm&threads=${threads}`);
    await waitReady(page, 300_000);
    const info = await page.evaluate(() => (window as any).__facepolicy.backend);
    for (const k of STEP_COUNTS) {
      runs.push({ backend: info.backend, threads: info.threads, asked: threads, threadsReason: info.threadsReason, k, ...(await timeSteps(page, k, resolve(BENCH_FIXTURES, 'speech_x2_48k.wav'))) });
    }
  }
  const atDefault = runs.filter((r) => r.k === manifest.scheduler.ddim_steps);
  const verdicts = atDefault.map((r) =>
    budget(`policy step p95 ≤ 100 ms at the default K (WASM, ${r.asked ?? r.threads} thread${(r.asked ?? r.threads) > 1 ? 's' : ''} asked, ${r.threads} used)`, `p95 ${f(r.step.p95)} ms, RTF ${f(r.rtfP95, 2)} at p95`, r.step.p95 <= 100));
  const one = atDefault.find((r) => r.threads === 1 && (r.asked ?? 1) === 1);
  if (one) {
    verdicts.push(
      budget(`audio encoder ≤ ${AUDIO_ENCODER_BAR_MS} ms per step (WASM, 1 thread; it reads ${manifest.windows.audio_window} samples a step, ${Math.round((manifest.windows.n_act * manifest.sample_rate) / manifest.fps)} of them new)`, `p50 ${f(one.parts.audioEncoder.p50)} ms, p95 ${f(one.parts.audioEncoder.p95)} ms`, one.parts.audioEncoder.p50 <= AUDIO_ENCODER_BAR_MS),
      budget(`the step's JavaScript and waiting between graph calls ≤ ${REST_BAR_MS} ms (WASM, 1 thread)`, `p50 ${f(one.parts.other.p50)} ms, p95 ${f(one.parts.other.p95)} ms`, one.parts.other.p50 <= REST_BAR_MS),
    );
  }
  for (const r of atDefault.filter((x) => (x.asked ?? 1) > 1)) {
    if (one) verdicts.push(budget(`${r.asked} threads asked no slower than 1 (p95, default K)`, `${f(r.step.p95)} ms against ${f(one.step.p95)} ms (${r.threads} used)`, r.step.p95 <= one.step.p95 * 1.05));
  }
  writeSection('2-policy-step', `Policy step, headless Chromium, ${manifest.name} model (N_act ${manifest.windows.n_act} frames = ${f(stepSeconds * 1000, 0)} ms of animation per step; RTF = seconds animated per second of compute)`, [stepTable(runs), '', ...verdicts].join('\n'), runs);
});

// ---------------------------------------------------------------- graph calls per model

/**
 * The served model and the folders in BENCH_COMPARE_MODELS (comma-separated), graph by graph, on
 * onnxruntime-web's WASM backend in this Node process (the same wasm as Chromium's, one thread),
 * their calls interleaved so that every model meets the same load.
 */
test('graph calls per model, onnxruntime-web WASM in Node, 1 thread', async () => {
  const ort = await import('onnxruntime-web');
  ort.env.wasm.numThreads = 1;
  const dirs = [MODEL_DIR, ...(process.env.BENCH_COMPARE_MODELS ?? '').split(',').map((d) => d.trim()).filter(Boolean).map((d) => resolve(d))];
  const speech = readPcm16(fixture('speech_48k.wav'));
  const models: { dir: string; m: Manifest; graphs: OrtGraphs; window: Float32Array; states: Float32Array; noisy: Float32Array; ms: Record<GraphName, number[]>; closureMs: number[] }[] = [];
  for (const dir of dirs) {
    const m = validateManifest(JSON.parse(readFileSync(resolve(dir, 'manifest.json'), 'utf8')), resolve(dir, 'manifest.json'));
    const bytes = (file: string) => { const b = readFileSync(resolve(dir, file)); return b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer; };
    const buffers = Object.fromEntries(GRAPH_NAMES.map((g) => [g, bytes(m.graphs[g].file)])) as Record<GraphName, ArrayBuffer>;
    // A guided model (contract section 6a) brings its closure detector, timed beside the others.
    const graphs = await OrtGraphs.create(ort as never, m, m.graphs.closure ? { ...buffers, closure: bytes(m.graphs.closure.file) } : buffers, 'wasm');
    // Speech from the middle of the sentence, 48 kHz taken every third sample (speed does not depend on the values).
    const window = Float32Array.from({ length: m.windows.audio_window }, (_, i) => speech.samples[(speech.samples.length >> 2) + 3 * i] ?? 0);
    const V3 = m.vertex_count * 3;
    const states = Float32Array.from({ length: m.windows.n_obs * V3 }, (_, i) => 0.01 * Math.sin(i));
    const noisy = Float32Array.from({ length: m.windows.horizon * V3 }, (_, i) => Math.sin(i * 0.7));
    models.push({ dir, m, graphs, window, states, noisy, ms: { audio_encoder: [], perception: [], denoiser: [] }, closureMs: [] });
  }
  const REPEAT = 40, SKIP_FIRST = 3;
  for (let r = 0; r < REPEAT + SKIP_FIRST; r++) {
    for (const x of models) {
      const t0 = performance.now();
      const feats = await x.graphs.encodeAudio(x.window);
      const t1 = performance.now();
      const obs = await x.graphs.observe(x.states, feats);
      const t2 = performance.now();
      await x.graphs.predictNoise(x.noisy, x.m.scheduler.train_timesteps - 1, obs);
      const t3 = performance.now();
      if (x.graphs.closure) await x.graphs.closure(feats);
      const t4 = performance.now();
      if (r >= SKIP_FIRST) { x.ms.audio_encoder.push(t1 - t0); x.ms.perception.push(t2 - t1); x.ms.denoiser.push(t3 - t2); }
      if (r >= SKIP_FIRST && x.graphs.closure) x.closureMs.push(t4 - t3);
    }
  }
  for (const x of models) await x.graphs.release();
  const rows = models.map((x) => {
    const st = Object.fromEntries(GRAPH_NAMES.map((g) => [g, stats(x.ms[g])])) as Record<GraphName, Stats>;
    const k = x.m.scheduler.ddim_steps;
    const fresh = Math.round((x.m.windows.n_act * x.m.sample_rate) / x.m.fps);
    return {
      // Folders compared with the served model may share its manifest name: the folder tells them apart.
      model: x.dir === MODEL_DIR ? x.m.name : `${x.m.name} (${basename(x.dir)})`, encoder: String((x.m as { config?: { audio_encoder?: string } }).config?.audio_encoder ?? '?'), window: x.m.windows.audio_window, fresh, k, st,
      closure: x.closureMs.length ? stats(x.closureMs) : null,
      graphsPerStep: st.audio_encoder.p50 + st.perception.p50 + k * st.denoiser.p50 + (x.closureMs.length ? stats(x.closureMs).p50 : 0),
    };
  });
  const text = [
    `onnxruntime-web ${JSON.parse(readFileSync(resolve(ROOT, 'node_modules/onnxruntime-web/package.json'), 'utf8')).version}, WASM, 1 thread, in Node; ${REPEAT} interleaved calls of each graph per model (the first ${SKIP_FIRST} left out). ms.`,
    '',
    table(['model', 'audio encoder', 'samples read a step (new)', 'audio enc. p50 (p95, min)', 'perception p50 (p95)', 'denoiser call p50 (p95)', 'K', 'closure detector p50', 'graphs per step p50'],
      rows.map((r) => [r.model, r.encoder, `${r.window} (${r.fresh}, ${f((100 * r.fresh) / r.window, 0)} %)`, `${f(r.st.audio_encoder.p50)} (${f(r.st.audio_encoder.p95)}, ${f(r.st.audio_encoder.min)})`,
        `${f(r.st.perception.p50)} (${f(r.st.perception.p95)})`, `${f(r.st.denoiser.p50)} (${f(r.st.denoiser.p95)})`, r.k, r.closure ? f(r.closure.p50) : '—', f(r.graphsPerStep)])),
    '',
    ...rows.map((r) => budget(`${r.model}: audio encoder ≤ ${AUDIO_ENCODER_BAR_MS} ms per step (WASM, 1 thread, Node)`, `p50 ${f(r.st.audio_encoder.p50)} ms, p95 ${f(r.st.audio_encoder.p95)} ms`, r.st.audio_encoder.p50 <= AUDIO_ENCODER_BAR_MS)),
  ].join('\n');
  writeSection('2b-graphs-per-model', 'Graph calls per model (onnxruntime-web WASM in Node, 1 thread)', text, rows);
});

// ---------------------------------------------------------------- native, FLOPs, MatMul ceiling

const isolated = { 'Cross-Origin-Opener-Policy': 'same-origin', 'Cross-Origin-Embedder-Policy': 'require-corp', 'Cross-Origin-Resource-Policy': 'same-origin' };

/** The onnxruntime-web build the app's inference worker imports, as the preview server serves it. */
function ortChunk(): string {
  const assets = resolve(ROOT, BENCH_DIST, 'assets');
  const name = readdirSync(assets).find((n) => /^ort\.wasm\.bundle\.min-.*\.js$/.test(n));
  if (!name) throw new Error(`${assets} has no ort.wasm.bundle chunk: the app build did not run or changed its onnxruntime-web import`);
  return `/assets/${name}`;
}

// A module worker that times MatMul graphs on that same onnxruntime-web build (its pthreads
// load the chunk from the server, as the app's do).
const MATMUL_WORKER = `
self.onmessage = async (e) => {
  const { threads, graphs, repeat, ortUrl } = e.data;
  try {
    const ort = await import(ortUrl);
    ort.env.wasm.numThreads = threads;
    const out = [];
    for (const g of graphs) {
      const res = await fetch(g.url);
      if (!res.ok) throw new Error(g.url + ': HTTP ' + res.status + ' ' + (await res.text()));
      const bytes = new Uint8Array(await res.arrayBuffer());
      const s = await ort.InferenceSession.create(bytes, { executionProviders: ['wasm'], graphOptimizationLevel: 'all' });
      const a = new ort.Tensor('float32', Float32Array.from({ length: g.m * g.k }, () => Math.random() - 0.5), [g.m, g.k]);
      for (let i = 0; i < 3; i++) await s.run({ a });
      const ms = [];
      for (let i = 0; i < repeat; i++) { const t = performance.now(); await s.run({ a }); ms.push(performance.now() - t); }
      out.push({ m: g.m, k: g.k, n: g.n, ms });
      await s.release();
    }
    self.postMessage({ out, isolated: self.crossOriginIsolated });
  } catch (err) { self.postMessage({ error: String(err && err.message || err) }); }
};`;

/** A blank isolated page, the MatMul worker and the MatMul graphs, on the app's origin. */
async function serveBenchFiles(context: BrowserContext): Promise<void> {
  await context.route('**/__bench/**', async (route) => {
    const path = new URL(route.request().url()).pathname.slice('/__bench/'.length);
    if (path === 'blank.html') return route.fulfill({ body: '<!doctype html><title>bench</title>', contentType: 'text/html', headers: isolated });
    if (path === 'matmul.worker.mjs') return route.fulfill({ body: MATMUL_WORKER, contentType: 'text/javascript', headers: isolated });
    const name = path.startsWith('matmul/') ? path.slice('matmul/'.length) : '';
    const file = resolve(BENCH_FIXTURES, 'matmul', name);
    if (!/^matmul-[\dx]+\.onnx$/.test(name) || !existsSync(file)) return route.fulfill({ status: 404, body: `no ${name} (the bench's setup writes them)` });
    return route.fulfill({ body: readFileSync(file), contentType: 'application/octet-stream', headers: isolated });
  });
}

interface MatmulRun { m: number; k: number; n: number; threads: number; ms: Stats; gflops: number }

async function wasmMatmul(page: Page, threads: number, shapes: { m: number; k: number; n: number }[]): Promise<MatmulRun[]> {
  const ortUrl = ortChunk();
  const r = await page.evaluate(({ threads, shapes, ortUrl }) => new Promise<any>((done) => {
    const w = new Worker('/__bench/matmul.worker.mjs', { type: 'module' });
    w.onmessage = (e) => { done(e.data); w.terminate(); };
    w.onerror = (e) => done({ error: e.message });
    w.postMessage({ threads, repeat: 30, ortUrl, graphs: shapes.map((s) => ({ ...s, url: `/__bench/matmul/matmul-${s.m}x${s.k}x${s.n}.onnx` })) });
  }), { threads, shapes, ortUrl });
  if (r.error) throw new Error(`MatMul on onnxruntime-web failed: ${r.error}`);
  if (threads > 1 && !r.isolated) throw new Error('the MatMul worker is not cross-origin isolated: onnxruntime-web would silently use 1 thread');
  return r.out.map((o: { m: number; k: number; n: number; ms: number[] }) => {
    const ms = stats(o.ms);
    return { m: o.m, k: o.k, n: o.n, threads, ms, gflops: (2 * o.m * o.k * o.n) / ms.p50 / 1e6 };
  });
}

test('native onnxruntime, FLOPs per step, MatMul ceiling', async ({ page, context }) => {
  const web = readSections().find((s) => s.name === '2-policy-step')?.data as WebRun[] | undefined;
  if (!web) throw new Error('the WASM policy-step section did not run; its numbers are needed for the ratios');
  const native: NativeResult[] = THREADS.map((t) => nativeBenchmark(t, STEP_COUNTS));
  const shapes = native[0].matmul.map(({ m, k, n }) => ({ m, k, n }));
  await serveBenchFiles(context);
  await page.goto('/__bench/blank.html');
  const wasmMm: MatmulRun[] = [];
  for (const t of THREADS) wasmMm.push(...(await wasmMatmul(page, t, shapes)));

  const ratioRows = web.map((w) => {
    const n = native.find((x) => x.threads === w.threads)!;
    const ns = n.steps.find((s) => s.k === w.k)!;
    return [w.threads, w.k, f(ns.p50), f(w.step.p50), f(w.step.p50 / ns.p50, 1),
      `${f(w.parts.audioEncoder.p50 / n.parts.audio_encoder.p50, 1)} / ${f(w.parts.perception.p50 / n.parts.perception.p50, 1)} / ${f(w.parts.denoiserCall.p50 / n.parts.denoiser_call.p50, 1)}`];
  });
  const flops = native[0].flops;
  const graphRows = Object.entries(flops.per_graph).map(([g, v]) => [g, f(v.total / 1e6, 1), Object.entries(v.by_op).map(([op, x]) => `${op} ${f(x / 1e6, 1)}`).join(', ')]);
  const [square, shaped] = shapes;
  const ceilRows: (string | number)[][] = [];
  for (const w of web) {
    const gf = flops.per_step[String(w.k)] / 1e9;
    const mm = wasmMm.filter((x) => x.threads === w.threads);
    ceilRows.push([`WASM (Chromium)`, w.threads, w.k, f(gf, 3), f(w.step.p50), f(gf / (w.step.p50 / 1000), 2), f(mm[0].gflops, 1), f(mm[1].gflops, 1), `${f((100 * gf) / (w.step.p50 / 1000) / mm[0].gflops, 0)} %`]);
  }
  for (const n of native) {
    for (const s of n.steps) {
      const gf = flops.per_step[String(s.k)] / 1e9;
      ceilRows.push([`native ORT`, n.threads, s.k, f(gf, 3), f(s.p50), f(gf / (s.p50 / 1000), 2), f(n.matmul[0].gflops, 1), f(n.matmul[1].gflops, 1), `${f((100 * gf) / (s.p50 / 1000) / n.matmul[0].gflops, 0)} %`]);
    }
  }
  const text = [
    `${native[0].runtime} against onnxruntime-web ${JSON.parse(readFileSync(resolve(ROOT, 'node_modules/onnxruntime-web/package.json'), 'utf8')).version} (WASM, Chromium), same model, same machine, same run.`,
    '',
    table(['threads', 'K', 'native step p50 ms', 'WASM step p50 ms', 'WASM / native', 'WASM / native per call: audio enc. / perception / denoiser'], ratioRows),
    '',
    'FLOPs per graph call (matrix ops: MatMul, Gemm, Conv, ConvTranspose, Einsum, GRU; a multiply-add = 2 FLOPs), MFLOP:',
    '',
    table(['graph', 'MFLOP', 'by op'], graphRows),
    '',
    `Achieved throughput per policy step against one MatMul's throughput in the same backend: ${square.m}×${square.k}×${square.n} (compute-bound) and ${shaped.m}×${shaped.k}×${shaped.n} (the denoiser's input projection, memory-bound):`,
    '',
    table(['backend', 'threads', 'K', 'GFLOP per step', 'step p50 ms', 'achieved GFLOP/s', `MatMul ${square.m}³ GFLOP/s`, `MatMul ${shaped.m}×${shaped.k}×${shaped.n} GFLOP/s`, `step / ${square.m}³ ceiling`], ceilRows),
  ].join('\n');
  writeSection('3-native-flops', 'Native onnxruntime, FLOPs and the MatMul ceiling', text, { native, wasmMatmul: wasmMm });
});
