import { execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { afterAll, beforeAll, describe, expect, it } from 'vitest';
import { readArticulationWeights, type Manifest } from '../../src/core/manifest';
import { articulateFrames, AudioStream, PolicyStream, type StepRecord } from '../../src/core/policy';
import { loadModel } from '../../src/player/model-loader';
import { folderFetch, maxAbs, readBuffer } from './golden';
import { describeGoldenModel, goldenLoop, openGoldenModel, type GoldenModel } from './golden-suite';
import { runPython } from './python';

// The articulation gain (docs/model-contract.md section 6b) against the Python reference: an
// untrained model with closure guidance and a gain is exported into a temporary folder, and its
// golden vectors (gained frames, un-gained states) run through the browser's loop.

const ROOT = resolve(import.meta.dirname, '../..');
const GAIN = 1.5, DEAD_ZONE_MM = 0.3;
let work: string;
const modelDir = () => join(work, 'articulated');

beforeAll(() => {
  work = mkdtempSync(join(tmpdir(), 'facepolicy-articulation-'));
  execFileSync(resolve(ROOT, '.venv/bin/facepolicy'), [
    'export', '--init', '--closure-guidance', '0.02', '0.2', '--articulation', String(GAIN), String(DEAD_ZONE_MM), '--out', modelDir(),
  ], { cwd: ROOT, env: { ...process.env, OMP_NUM_THREADS: '1' }, stdio: 'pipe' });
}, 240_000);

afterAll(() => { if (work) rmSync(work, { recursive: true, force: true }); });

describeGoldenModel('golden vectors of a model with closure guidance and an articulation gain (onnxruntime-web WASM in Node)', modelDir);

describe('the articulation gain', () => {
  let model: GoldenModel;
  beforeAll(async () => { model = await openGoldenModel(modelDir()); });
  afterAll(async () => { await model?.graphs.release(); });

  const templateOf = (m: GoldenModel) => m.golden.f32(m.golden.index.stream.steps[0].states as string).slice(0, 3 * m.manifest.vertex_count);

  it('is in the export\'s manifest as asked for, with weights 0 away from the mouth, 1 on the lips and fractional between', () => {
    const a = model.manifest.articulation!;
    expect(model.manifest.schema_version).toBeGreaterThanOrEqual(4);
    expect([a.gain, a.dead_zone]).toEqual([GAIN, DEAD_ZONE_MM / 1000]);
    const w = Array.from(model.articulationWeights!);
    expect(w.some((x) => x === 0) && w.some((x) => x === 1) && w.some((x) => x > 0 && x < 1)).toBe(true);
    // The lips move with full weight; the upper face not at all.
    const { lip, upper_face: upper } = model.manifest.regions;
    expect(Math.max(...lip.map((v) => w[v]))).toBe(1);
    expect(Math.max(...upper.map((v) => w[v]))).toBe(0);
  });

  it('is the Python reference\'s articulate_frames, bit for bit', () => {
    const { manifest } = model;
    const V = manifest.vertex_count, d0 = manifest.articulation!.dead_zone;
    const template = templateOf(model);
    // Frame j moves every vertex by a multiple of the dead zone along a direction of its own:
    // none, well inside, just inside, at, just beyond, twice and ten times beyond it.
    const scales = [0, 0.4, 0.999, 1, 1.001, 2, 10];
    const frames = new Float32Array(scales.length * 3 * V);
    for (const [j, s] of scales.entries()) {
      for (let v = 0; v < V; v++) {
        const u = [Math.sin(1.3 * v + 0.2), Math.cos(0.7 * v), Math.sin(0.31 * v + 1)];
        const norm = Math.hypot(u[0], u[1], u[2]);
        for (let c = 0; c < 3; c++) frames[(j * V + v) * 3 + c] = template[3 * v + c] + (s * d0 * u[c]) / norm;
      }
    }
    const synthetic = Float32Array.from({ length: V }, (_, v) => (v % 5) / 4);
    for (const [weights, gain] of [[model.articulationWeights!, GAIN], [synthetic, 0.6], [synthetic, 4]] as const) {
      const ours = frames.slice();
      articulateFrames(ours, template, weights, gain, d0);
      const theirs = runPython<number[]>(
        'from facepolicy.contract.articulation import articulate_frames\n' +
        'f = np.array(inp["frames"], np.float32).reshape(inp["n"], -1, 3)\n' +
        'out = articulate_frames(f, np.array(inp["template"], np.float32).reshape(-1, 3), np.array(inp["weights"], np.float32), inp["gain"], inp["dead_zone"])\n' +
        'assert out.dtype == np.float32\n' +
        'print(json.dumps(out.reshape(-1).tolist()))',
        { frames: Array.from(frames), n: scales.length, template: Array.from(template), weights: Array.from(weights), gain, dead_zone: d0 });
      expect(theirs.length).toBe(ours.length);
      expect(Array.from(ours), `gain ${gain}`).toEqual(theirs);
      // Not the identity: the frames beyond the dead zone move where the weight is not 0, the others do not.
      const size = 3 * V;
      const moved = (j: number) => maxAbs(ours.subarray(j * size, (j + 1) * size), frames.subarray(j * size, (j + 1) * size));
      expect([moved(0), moved(1)], `gain ${gain}`).toEqual([0, 0]);
      expect(moved(6), `gain ${gain}`).toBeGreaterThan(d0 * Math.abs(gain - 1));
    }
  });

  /** The golden clip's first `n` steps through `loop`, with their records. */
  async function run(loop: PolicyStream, n: number): Promise<{ frames: Float32Array[]; records: StepRecord[] }> {
    const input = new AudioStream();
    input.append(model.golden.f32(model.golden.index.stream.audio));
    const frames: Float32Array[] = [], records: StepRecord[] = [];
    for (let k = 0; k < n; k++) frames.push(await loop.step(input.window(loop.windows.audioWindowStart(loop.c), loop.audioWindow), (r) => records.push(r)));
    return { frames, records };
  }

  it('acts on the emitted frames only: the history is that of gain 1, and gain 1 emits the frames of the same model without a gain', async () => {
    const steps = Math.min(3, model.golden.index.stream.steps.length);
    const gained = await run(goldenLoop(model), steps);
    const offLoop = goldenLoop(model);
    offLoop.articulationGain = 1;
    const off = await run(offLoop, steps);
    // The same model without its articulation block (and so without weights): the loop of sections 6 and 6a.
    const plainManifest: Manifest = { ...model.manifest, articulation: undefined };
    const s = model.golden.index.stream;
    const noises = s.steps.map((st) => model.golden.f32(st.noise as string));
    const plainLoop = new PolicyStream(plainManifest, templateOf(model), model.graphs, (k) => noises[k], { closurePose: model.closurePose });
    plainLoop.ddimSteps = s.ddim_steps;
    plainLoop.initialNoiseScale = s.noise_scale ?? 1;
    const plain = await run(plainLoop, steps);
    const { n_obs: nObs, n_act: nAct } = model.manifest.windows;
    const V3 = 3 * model.manifest.vertex_count;
    const a = model.manifest.articulation!;
    for (let k = 0; k < steps; k++) {
      expect(Array.from(off.frames[k]), `step ${k}: gain 1 is the loop without a gain`).toEqual(Array.from(plain.frames[k]));
      expect(Array.from(gained.records[k].states), `step ${k}: the history is not gained`).toEqual(Array.from(off.records[k].states));
      const expected = off.frames[k].slice();
      articulateFrames(expected, templateOf(model), model.articulationWeights!, a.gain, a.dead_zone);
      expect(Array.from(gained.frames[k]), `step ${k}: the emitted frames are the loop's, gained`).toEqual(Array.from(expected));
    }
    // The untrained model moves the lips beyond the dead zone, so the gain shows; and the next
    // step's history holds the step's frames before the gain, not those emitted.
    expect(maxAbs(gained.frames[0], off.frames[0])).toBeGreaterThan(1e-5);
    expect(nObs).toBeGreaterThanOrEqual(nAct);
    const kept = gained.records[1].states.subarray((nObs - nAct) * V3);
    expect(Array.from(kept)).toEqual(Array.from(off.frames[0]));
    expect(maxAbs(kept, gained.frames[0])).toBeGreaterThan(1e-5);
  });

  it('the loader fetches the export\'s articulation weights, hash-checked', async () => {
    const loaded = await loadModel('http://localhost/models/articulated/', undefined, folderFetch(modelDir(), { prefix: '/models/articulated/' }), { cache: false });
    expect(loaded.manifest.articulation).toMatchObject({ gain: GAIN, weights: { file: 'articulation.bin' } });
    const file = join(modelDir(), 'articulation.bin');
    expect(Array.from(loaded.articulationWeights!)).toEqual(Array.from(readArticulationWeights(readBuffer(file), loaded.manifest.vertex_count, file)));
    expect(loaded.cache!.fromNetwork).toContain('articulation.bin');
  });
});
