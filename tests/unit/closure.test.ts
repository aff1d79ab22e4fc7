import { execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { afterAll, beforeAll, describe, expect, it } from 'vitest';
import { readClosurePose } from '../../src/core/manifest';
import { AudioStream, guideFrames, type StepRecord } from '../../src/core/policy';
import { loadModel } from '../../src/player/model-loader';
import { GraphClock } from '../../workers/graph-clock';
import { folderFetch, maxAbs, readBuffer } from './golden';
import { describeGoldenModel, goldenLoop, openGoldenModel, type GoldenModel } from './golden-suite';
import { runPython } from './python';

// Closure guidance (docs/model-contract.md section 6a) against the Python reference: an untrained
// guided model is exported into a temporary folder, and its golden vectors run through the
// browser's loop exactly as the shipped model's do.

const ROOT = resolve(import.meta.dirname, '../..');
const FROM = 0.02, TO = 0.2;
let work: string;
const guidedDir = () => join(work, 'guided');

beforeAll(() => {
  work = mkdtempSync(join(tmpdir(), 'facepolicy-closure-'));
  execFileSync(resolve(ROOT, '.venv/bin/facepolicy'), ['export', '--init', '--closure-guidance', String(FROM), String(TO), '--out', guidedDir()], {
    cwd: ROOT, env: { ...process.env, OMP_NUM_THREADS: '1' }, stdio: 'pipe',
  });
}, 240_000);

afterAll(() => { if (work) rmSync(work, { recursive: true, force: true }); });

describeGoldenModel('golden vectors of a guided model (onnxruntime-web WASM in Node)', guidedDir);

describe('closure guidance', () => {
  let model: GoldenModel;
  beforeAll(async () => { model = await openGoldenModel(guidedDir()); });
  afterAll(async () => { await model?.graphs.release(); });

  it('is the Python reference\'s guide_frames, bit for bit', () => {
    const { manifest, closurePose } = model;
    const V = manifest.vertex_count, n = 6;
    const template = model.golden.f32(model.golden.index.stream.steps[0].states as string).subarray(0, 3 * V);
    // Frames near the template; probabilities below, at and between the range's ends, and above it.
    const frames = Float32Array.from({ length: n * 3 * V }, (_, i) => template[i % (3 * V)] + 0.003 * Math.sin(0.37 * i));
    const p = Float32Array.from([0, FROM, 0.05, 0.137, TO, 0.9]);
    const ours = frames.slice();
    guideFrames(ours, p, closurePose!, Math.fround(FROM), Math.fround(TO - FROM));
    const theirs = runPython<number[]>(
      'from facepolicy.contract.closure import guide_frames\n' +
      'f = np.array(inp["frames"], np.float32).reshape(len(inp["p"]), -1, 3)\n' +
      'out = guide_frames(f, np.array(inp["p"], np.float32), np.array(inp["pose"], np.float32).reshape(-1, 4), inp["lo"], inp["hi"])\n' +
      'print(json.dumps(out.reshape(-1).tolist()))',
      { frames: Array.from(frames), p: Array.from(p), pose: Array.from(closurePose!), lo: FROM, hi: TO });
    expect(theirs.length).toBe(ours.length);
    expect(Array.from(ours)).toEqual(theirs);
    // Not the identity: frames with p above the range's start move, those at or below it do not.
    const size = 3 * V;
    const moved = (j: number) => maxAbs(ours.subarray(j * size, (j + 1) * size), frames.subarray(j * size, (j + 1) * size));
    expect([moved(0), moved(1)]).toEqual([0, 0]);
    for (const j of [2, 3, 4, 5]) expect(moved(j)).toBeGreaterThan(1e-4);
  });

  it('refuses a non-finite probability instead of writing NaN into the face', () => {
    const V = model.manifest.vertex_count;
    const frames = new Float32Array(2 * 3 * V).fill(0.01);
    expect(() => guideFrames(frames, [0.5, Number.NaN], model.closurePose!, Math.fround(FROM), Math.fround(TO - FROM)))
      .toThrow(/closure detector gave NaN for frame 1/);
  });

  it('switched off, a step gives the unguided frames, and guiding those gives the guided step', async () => {
    const { golden } = model;
    const s = golden.index.stream;
    const input = new AudioStream();
    input.append(golden.f32(s.audio));
    const guided = goldenLoop(model);
    const plain = goldenLoop(model);
    plain.closureGuidance = false;
    let rec: StepRecord | undefined, plainRec: StepRecord | undefined;
    const window = input.window(guided.windows.audioWindowStart(0), guided.audioWindow);
    const on = await guided.step(window, (r) => { rec = r; });
    const off = await plain.step(window, (r) => { plainRec = r; });
    expect(plainRec!.closure).toBeUndefined();
    // The untrained detector's probabilities lie inside the range, so guidance moves the lips.
    expect(maxAbs(on, off)).toBeGreaterThan(10 * golden.index.tolerance.stream_frames_m);
    const { n_obs: nObs, n_act: nAct } = model.manifest.windows;
    const c = model.manifest.closure!;
    const again = off.slice();
    guideFrames(again, rec!.closure!.subarray(nObs - 1, nObs - 1 + nAct), model.closurePose!, Math.fround(c.from), Math.fround(c.to - c.from));
    expect(Array.from(again)).toEqual(Array.from(on));
  });

  it('the worker\'s graph clock times the detector and changes nothing in the step', async () => {
    const input = new AudioStream();
    input.append(model.golden.f32(model.golden.index.stream.audio));
    const plain = goldenLoop(model), timed = goldenLoop(model);
    const clock = new GraphClock(timed.graphs);
    timed.graphs = clock;
    const window = input.window(0, plain.audioWindow);
    expect(Array.from(await timed.step(window))).toEqual(Array.from(await plain.step(window)));
    const parts = clock.parts(1e6);
    expect(parts.closureMs).toBeGreaterThan(0);
    expect(parts.otherMs).toBeCloseTo(1e6 - parts.audioEncoderMs - parts.perceptionMs - parts.denoiserMs - parts.closureMs!, 6);
  });

  it('the loader fetches the export\'s closure detector and pose, hash-checked', async () => {
    const loaded = await loadModel('http://localhost/models/guided/', undefined, folderFetch(guidedDir(), { prefix: '/models/guided/' }), { cache: false });
    expect(loaded.manifest.closure).toMatchObject({ graph: 'closure', from: FROM, to: TO });
    expect(loaded.graphs.closure!.byteLength).toBe(readFileSync(join(guidedDir(), 'closure.onnx')).byteLength);
    expect(Array.from(loaded.closurePose!)).toEqual(Array.from(readClosurePose(loaded.manifest, readBuffer(join(guidedDir(), 'closure.bin')), 'closure.bin')));
  });
});
