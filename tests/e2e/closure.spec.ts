import { expect, test } from '@playwright/test';
import type { Server } from 'node:http';
import { fixture, manifestJson, readPcm16 } from './helpers';
import { installFrameRecorders } from './frame-recorders';
import { startLibraryServer } from './live-page';

// Closure guidance switched on and off through the library as pages use it (dist-lib/), with the
// shipped guided model: the same speech, the same seed (every file stream starts from seed 1),
// frames compared by their index, so how fast this machine is does not matter.
let server: Server | undefined;
let base = '';

test.beforeAll(async () => {
  test.setTimeout(180_000);
  ({ server, url: base } = await startLibraryServer());
});

test.afterAll(() => { server?.close(); });

test('closure guidance: on by default, off by attribute and by setter, switched live; off gives the plain frames', async ({ page }) => {
  test.setTimeout(240_000);
  const manifest = manifestJson();
  test.skip(!manifest.closure, 'models/default has no closure guidance');
  const audio = readPcm16(fixture('speech_22k.wav')); // "… Papa made a big map, and Bob ate a bagel …"
  await page.addInitScript(installFrameRecorders);
  await page.goto(`${base}/blank/`);
  const result = await page.evaluate(async ({ rate, samples, lip, upper }) => {
    const lib = await import('/dist-lib/facepolicy.js' as string);
    lib.defineFacePolicyElement();
    // One thread on WASM: the same graph calls give the same numbers run after run.
    const common = { model: '/models/default/', textures: 'plain', ddimSteps: 1, assetsBase: '/dist-lib/', backend: 'wasm', threads: 1 } as const;
    const box = () => { const d = document.createElement('div'); d.style.width = d.style.height = '160px'; document.body.append(d); return d; };
    const face = lib.createFace(box(), common);
    const el = document.createElement('face-policy') as any;
    for (const [k, v] of Object.entries({ model: common.model, textures: 'plain', 'ddim-steps': '1', assets: '/dist-lib/', backend: 'wasm', threads: '1', 'closure-guidance': 'off' })) el.setAttribute(k, v);
    document.body.append(el);
    await face.loaded();
    await el.player.loaded();
    const defaults = { has: face.hasClosureGuidance, on: face.closureGuidance, elementOn: el.closureGuidance, elementPlayerOn: el.player.closureGuidance };

    const play = (target: any) => (window as any).playCollecting(target, samples, rate);
    /** Per common frame index: the largest distance between the two runs over `vertices`. */
    const distance = (a: Map<number, Float32Array>, b: Map<number, Float32Array>, vertices: number[] | null) => {
      const out: { index: number; max: number }[] = [];
      for (const [index, va] of a) {
        const vb = b.get(index);
        if (!vb) continue;
        let max = 0;
        const n = vertices ? vertices.length : va.length / 3;
        for (let j = 0; j < n; j++) {
          const k = 3 * (vertices ? vertices[j] : j);
          max = Math.max(max, Math.hypot(va[k] - vb[k], va[k + 1] - vb[k + 1], va[k + 2] - vb[k + 2]));
        }
        out.push({ index, max });
      }
      return out.sort((x, y) => x.index - y.index);
    };

    const guided = await play(face); // the default: on
    const byAttribute = await play(el); // closure-guidance="off", sharing the face's worker
    face.closureGuidance = false;
    const afterSetter = face.closureGuidance;
    const bySetter = await play(face);
    face.closureGuidance = true;
    const again = await play(face);

    const push = (between: () => void) => (window as any).pushInTwoChunks(face, samples, rate, between);
    face.closureGuidance = false;
    const pushedOff = await push(() => {});
    const pushedLive = await push(() => { face.closureGuidance = true; }); // switched on mid-utterance
    const live = distance(pushedOff.frames, pushedLive.frames, lip);

    const indices = (r: { frames: Map<number, Float32Array> }) => [...r.frames.keys()].sort((x, y) => x - y);
    const summary = {
      defaults,
      afterSetter,
      ends: [guided, byAttribute, bySetter, again, pushedOff, pushedLive].map((r) => r.end),
      errors: [guided, byAttribute, bySetter, again, pushedOff, pushedLive].flatMap((r) => r.errors),
      live: { before: pushedLive.before, frames: pushedLive.frames.size, framesOff: pushedOff.frames.size, lip: live },
      indices: [guided, byAttribute, bySetter, again].map(indices),
      lip: distance(guided.frames, bySetter.frames, lip),
      upper: distance(guided.frames, bySetter.frames, upper),
      offRuns: Math.max(...distance(byAttribute.frames, bySetter.frames, null).map((d) => d.max)),
      onRuns: Math.max(...distance(guided.frames, again.frames, null).map((d) => d.max)),
    };
    face.dispose();
    el.remove();
    return summary;
  }, { rate: audio.rate, samples: Array.from(audio.samples), lip: manifest.regions.lip as number[], upper: manifest.regions.upper_face as number[] });

  expect(result.errors).toEqual([]);
  expect(result.ends).toEqual(['ended', 'ended', 'ended', 'ended', 'ended', 'ended']);
  expect(result.defaults).toEqual({ has: true, on: true, elementOn: false, elementPlayerOn: false });
  expect(result.afterSetter).toBe(false);
  // Every run gave the same frames, by index.
  for (const idx of result.indices.slice(1)) expect(idx).toEqual(result.indices[0]);
  const nAct: number = manifest.windows.n_act;
  expect(result.lip.length).toBeGreaterThan(4 * nAct);

  const mm = (m: number) => (m * 1000).toFixed(2);
  const lipMax = Math.max(...result.lip.map((d) => d.max));
  const moved = result.lip.filter((d) => d.max > 0.5e-3).length;
  console.log(`closure guidance on vs off: lips differ by up to ${mm(lipMax)} mm, by more than 0.5 mm in ${moved} of ${result.lip.length} frames; ` +
    `off (attribute) vs off (setter) ${mm(result.offRuns)} mm, on vs on ${mm(result.onRuns)} mm`);
  // Guidance moves the lips: by a millimetre or more somewhere in a sentence full of /p b m/.
  expect(lipMax).toBeGreaterThan(1e-3);
  // The first step runs from the same state with the same noise: guidance only pulls the mouth,
  // so the upper face of its frames is exactly the unguided one.
  const firstStep = result.upper.filter((d) => d.index >= 1 && d.index <= nAct);
  expect(firstStep.map((d) => d.index)).toEqual(Array.from({ length: nAct }, (_, i) => i + 1));
  for (const d of firstStep) expect(d.max, `upper face, frame ${d.index}`).toBe(0);
  // Off is off whichever way it was set (the element's attribute, the setter), and switching it
  // back on gives the guided frames again: same settings, same frames.
  expect(result.offRuns).toBeLessThan(1e-6);
  expect(result.onRuns).toBeLessThan(1e-6);

  // Switched on while pushed audio plays: what was computed before is the unguided stream's, and
  // the rest of the sentence ("… a big map, and Bob ate a bagel …") is guided.
  const { before, lip: liveLip } = result.live;
  console.log(`switched on after frame ${before} of ${result.live.frames}: lips differ by up to ${mm(Math.max(...liveLip.map((d) => d.max)))} mm afterwards`);
  expect(result.live.frames).toBe(result.live.framesOff);
  expect(before).toBeGreaterThanOrEqual(3 * nAct);
  for (const d of liveLip.filter((d) => d.index <= before)) expect(d.max, `lips, frame ${d.index}, before the switch`).toBe(0);
  expect(Math.max(...liveLip.filter((d) => d.index > before).map((d) => d.max))).toBeGreaterThan(1e-3);
});
