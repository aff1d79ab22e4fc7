import { expect, test } from '@playwright/test';
import { execFileSync } from 'node:child_process';
import { mkdtempSync, rmSync } from 'node:fs';
import type { Server } from 'node:http';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import { readArticulationWeights, validateManifest } from '../../src/core/manifest';
import { articulateFrames } from '../../src/core/policy';
import { loadGolden, readBuffer, shippedManifest } from '../unit/golden';
import { fixture, readPcm16 } from './helpers';
import { installFrameRecorders } from './frame-recorders';
import { startLibraryServer } from './live-page';

// The articulation gain (docs/model-contract.md section 6b) through the library as pages use it
// (dist-lib/): the model's gain by default, `articulation-gain` on the element, the setter, a
// change while pushed audio plays, and a gain out of range. The model is an untrained export of
// this test's own with a gain (the shipped one may not have one); the same speech and seed
// (every stream starts from seed 1), frames compared by their index, so how fast this machine is
// does not matter.
const ROOT = resolve(import.meta.dirname, '../..');
const GAIN = 2, DEAD_ZONE_MM = 0.3;
let server: Server | undefined;
let base = '';
let work = '';
const modelDir = () => join(work, 'articulated');

test.beforeAll(async () => {
  test.setTimeout(300_000);
  work = mkdtempSync(join(tmpdir(), 'articulation-spec-'));
  execFileSync(resolve(ROOT, '.venv/bin/facepolicy'), ['export', '--init', '--articulation', String(GAIN), String(DEAD_ZONE_MM), '--out', modelDir()], {
    cwd: ROOT, env: { ...process.env, OMP_NUM_THREADS: '1' }, stdio: 'pipe',
  });
  ({ server, url: base } = await startLibraryServer({ mounts: { '/gained/': modelDir() } }));
});

test.afterAll(() => {
  server?.close();
  if (work) rmSync(work, { recursive: true, force: true });
});

test('articulation gain: the model\'s by default, 1 by attribute and by setter, switched live, refused out of range; only the emitted frames are gained', async ({ page }) => {
  test.setTimeout(300_000);
  const manifest = validateManifest(shippedManifest(modelDir()), 'manifest.json');
  const V = manifest.vertex_count;
  const weightsFile = join(modelDir(), manifest.articulation!.weights.file);
  const weights = readArticulationWeights(readBuffer(weightsFile), V, weightsFile);
  const unweighted = Array.from({ length: V }, (_, v) => v).filter((v) => weights[v] === 0);
  expect(unweighted.length).toBeGreaterThan(V / 2); // the gain acts around the mouth only
  const audio = readPcm16(fixture('speech_22k.wav'));
  const sampled = [1, 2, 3, 8, 9, 30, 31, 60, 61, 90, 120]; // frames returned whole, to check against articulateFrames
  await page.addInitScript(installFrameRecorders);
  await page.goto(`${base}/blank/`);
  const result = await page.evaluate(async ({ rate, samples, unweighted, sampled }) => {
    const lib = await import('/dist-lib/facepolicy.js' as string);
    lib.defineFacePolicyElement();
    // One thread on WASM: the same graph calls give the same numbers run after run.
    const common = { model: '/gained/', textures: 'plain', ddimSteps: 1, assetsBase: '/dist-lib/', backend: 'wasm', threads: 1 } as const;
    const box = () => { const d = document.createElement('div'); d.style.width = d.style.height = '160px'; document.body.append(d); return d; };
    const face = lib.createFace(box(), common);
    const element = (gain: string) => {
      const el = document.createElement('face-policy') as any;
      for (const [k, v] of Object.entries({ model: common.model, textures: 'plain', 'ddim-steps': '1', assets: '/dist-lib/', backend: 'wasm', threads: '1', 'articulation-gain': gain })) el.setAttribute(k, v);
      return el;
    };
    const el = element('1');
    const bad = element('9');
    const badErrors: string[] = [];
    bad.addEventListener('error', (e: any) => badErrors.push(`${e.detail.code}: ${e.detail.message}`));
    document.body.append(el, bad);
    await Promise.all([face.loaded(), el.player.loaded(), bad.player.loaded()]);
    const defaults = {
      has: face.hasArticulation, gain: face.articulationGain, elementGain: el.articulationGain, elementPlayerGain: el.player.articulationGain,
      badAttribute: bad.articulationGain, badPlayerGain: bad.player.articulationGain,
    };
    let setterError = '';
    try { face.articulationGain = 0; } catch (e: any) { setterError = `${e.code}: ${e.message}`; }

    const play = (target: any) => (window as any).playCollecting(target, samples, rate);
    /** Per common frame index: the largest coordinate difference between two runs, over `vertices` (null: all). */
    const distance = (a: Map<number, Float32Array>, b: Map<number, Float32Array>, vertices: number[] | null) => {
      const out: { index: number; max: number }[] = [];
      for (const [index, va] of a) {
        const vb = b.get(index);
        if (!vb) continue;
        let max = 0;
        if (vertices) for (const v of vertices) for (let c = 0; c < 3; c++) max = Math.max(max, Math.abs(va[3 * v + c] - vb[3 * v + c]));
        else for (let k = 0; k < va.length; k++) max = Math.max(max, Math.abs(va[k] - vb[k]));
        out.push({ index, max });
      }
      return out.sort((x, y) => x.index - y.index);
    };

    const gained = await play(face); // the model's gain
    const byAttribute = await play(el); // articulation-gain="1", sharing the face's worker
    face.articulationGain = 1;
    const afterSetter = face.articulationGain;
    const bySetter = await play(face);
    face.articulationGain = undefined; // back to the model's
    const afterReset = face.articulationGain;
    const again = await play(face);

    const push = (between: () => void) => (window as any).pushInTwoChunks(face, samples, rate, between);
    const pushedOn = await push(() => {});
    face.articulationGain = 1;
    const pushedOff = await push(() => {});
    face.articulationGain = undefined;
    const pushedLive = await push(() => { face.articulationGain = 1; }); // switched off mid-utterance
    const live = {
      before: pushedLive.before, frames: pushedLive.frames.size, framesOn: pushedOn.frames.size, framesOff: pushedOff.frames.size,
      toOn: distance(pushedLive.frames, pushedOn.frames, null), toOff: distance(pushedLive.frames, pushedOff.frames, null),
    };

    const indices = (r: { frames: Map<number, Float32Array> }) => [...r.frames.keys()].sort((x, y) => x - y);
    const summary = {
      defaults, setterError, badErrors, afterSetter, afterReset,
      ends: [gained, byAttribute, bySetter, again, pushedOn, pushedOff, pushedLive].map((r) => r.end),
      errors: [gained, byAttribute, bySetter, again, pushedOn, pushedOff, pushedLive].flatMap((r) => r.errors),
      indices: [gained, byAttribute, bySetter, again].map(indices),
      all: distance(gained.frames, bySetter.frames, null),
      unweighted: Math.max(...distance(gained.frames, bySetter.frames, unweighted).map((d) => d.max)),
      offRuns: Math.max(...distance(byAttribute.frames, bySetter.frames, null).map((d) => d.max)),
      onRuns: Math.max(...distance(gained.frames, again.frames, null).map((d) => d.max)),
      live,
      sampled: sampled.filter((i) => gained.frames.has(i) && bySetter.frames.has(i))
        .map((i) => ({ index: i, on: Array.from(gained.frames.get(i)!), off: Array.from(bySetter.frames.get(i)!) })),
    };
    face.dispose();
    el.remove();
    bad.remove();
    return summary;
  }, { rate: audio.rate, samples: Array.from(audio.samples), unweighted, sampled });

  expect(result.errors).toEqual([]);
  expect(result.ends).toEqual(Array(7).fill('ended'));
  expect(result.defaults).toEqual({ has: true, gain: GAIN, elementGain: 1, elementPlayerGain: 1, badAttribute: 9, badPlayerGain: GAIN });
  expect(result.setterError).toMatch(/^inference-failed: The articulation gain must be a finite number with 0 < gain <= 4 \(1: off\), not 0\.$/);
  expect(result.badErrors).toEqual(['inference-failed: The articulation gain must be a finite number with 0 < gain <= 4 (1: off), not 9.']);
  expect([result.afterSetter, result.afterReset]).toEqual([1, GAIN]);
  for (const idx of result.indices.slice(1)) expect(idx).toEqual(result.indices[0]);
  const nAct = manifest.windows.n_act;
  expect(result.all.length).toBeGreaterThan(4 * nAct);

  const mm = (m: number) => (m * 1000).toFixed(3);
  const most = Math.max(...result.all.map((d) => d.max));
  console.log(`gain ${GAIN} vs 1: frames differ by up to ${mm(most)} mm; away from the mouth by ${mm(result.unweighted)} mm; ` +
    `1 (attribute) vs 1 (setter) ${mm(result.offRuns)} mm, the model's gain twice ${mm(result.onRuns)} mm`);
  // The gain shows on the mouth, and nowhere else: the history is not gained, so the rest of the
  // face follows exactly the same path.
  expect(most).toBeGreaterThan(1e-5);
  expect(result.unweighted).toBe(0);
  // Same settings, same frames, whichever way they were set.
  expect(result.offRuns).toBe(0);
  expect(result.onRuns).toBe(0);
  // What the page shows is the loop's frame gained as the contract says, bit for bit.
  const template = loadGolden(modelDir()).f32(loadGolden(modelDir()).index.stream.steps[0].states as string).slice(0, 3 * V);
  expect(result.sampled.length).toBeGreaterThan(5);
  for (const { index, on, off } of result.sampled) {
    const expected = Float32Array.from(off);
    articulateFrames(expected, template, weights, GAIN, manifest.articulation!.dead_zone);
    expect(on, `frame ${index}`).toEqual(Array.from(expected));
  }

  // Switched off while pushed audio plays: each frame is either the gained run's or the plain
  // run's (the history is the same in both), the gained ones first, and the switch took hold.
  const { live } = result;
  expect([live.frames, live.framesOn]).toEqual([live.framesOff, live.framesOff]);
  // ('both': a frame the gain leaves alone, all of the mouth inside the dead zone.)
  const kinds = live.toOn.map((d, i) => {
    const on = d.max === 0, off = live.toOff[i].max === 0;
    return on && off ? 'both' : on ? 'on' : off ? 'off' : `neither (frame ${d.index})`;
  });
  expect(kinds.filter((k) => k.startsWith('neither'))).toEqual([]);
  const firstOff = kinds.indexOf('off');
  expect(firstOff, 'the switch took hold').toBeGreaterThan(0);
  expect(kinds.slice(firstOff).filter((k) => k === 'on')).toEqual([]);
  expect(live.toOn[firstOff].index).toBeGreaterThan(live.before);
  expect(kinds.slice(0, firstOff)).toContain('on');
  console.log(`switched to gain 1 after frame ${live.before} of ${live.frames}: gained up to frame ${live.toOn[firstOff].index - 1}`);
});
