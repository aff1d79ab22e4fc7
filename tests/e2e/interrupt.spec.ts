import { expect, test } from '@playwright/test';
import type { Server } from 'node:http';
import { manifestJson } from './helpers';
import { openFace, startLibraryServer } from './live-page';

// interrupt() as a voice agent uses it: the user talks over the agent, the agent's speech is cut,
// the face must settle at once and the next answer must animate in sync, however often it happens.

test.use({ viewport: { width: 800, height: 500 } });

let server: Server;
let base = '';
test.beforeAll(async () => {
  test.setTimeout(180_000);
  ({ server, url: base } = await startLibraryServer());
});
test.afterAll(() => server?.close());

const m = manifestJson();
const lip: number[] = m.regions.lip;

test('20 interrupts in 5 s: the face is at rest 200 ms (face time) after each, no frame of a cut utterance is shown, and the next utterance is in sync', async ({ page }) => {
  test.setTimeout(240_000);
  await openFace(page, base);
  const r = await page.evaluate(async (lip) => {
    const w = window as any;
    const face = w.face;
    const pcm: Int16Array = await w.loadPcm('/fixtures/speech_48k.wav');
    const rate = 48000, chunk = rate / 50;
    const rest: Float32Array = face.template.restPositions;
    /** How far the lips are from the template's neutral pose (largest lip vertex distance). */
    const fromRest = (v: ArrayLike<number>) => {
      let d = 0;
      for (const i of lip) d = Math.max(d, Math.hypot(v[3 * i] - rest[3 * i], v[3 * i + 1] - rest[3 * i + 1], v[3 * i + 2] - rest[3 * i + 2]));
      return d;
    };
    const lipsOf = (v: Float32Array) => lip.flatMap((i: number) => [v[3 * i], v[3 * i + 1], v[3 * i + 2]]);
    /** Pushes `seconds` of the sentence from `from` seconds on, as a TTS burst (all chunks at once). */
    const pushSpeech = (from: number, seconds: number) => {
      const a = Math.round(from * rate), b = Math.min(pcm.length, a + Math.round(seconds * rate));
      for (let i = a; i < b; i += chunk) face.push(pcm.subarray(i, Math.min(b, i + chunk)), rate);
    };
    /** Every frame event until `end` (index and lips). */
    const utterance = async (start: () => void) => {
      const frames: { index: number; at: number; lips: number[] }[] = [];
      const onFrame = (e: any) => frames.push({ index: e.detail.index, at: performance.now() / 1000, lips: lipsOf(e.detail.vertices) });
      face.addEventListener('frame', onFrame);
      const ended = new Promise<any>((ok) => face.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
      const t0 = performance.now() / 1000;
      start();
      const end = await ended;
      face.removeEventListener('frame', onFrame);
      return { frames, end, t0 };
    };
    const whole = () => { pushSpeech(0, 10); face.end(); };

    // The sentence once on the fresh face: what its frames are.
    const reference = await utterance(whole);

    // The face's pose on its own clock, every few ms: [face time, distance from rest]. With nothing
    // playing and no ease under way the player has no pose of its own: it holds the rest pose
    // (drawn at its next display frame, checked on screen at the end).
    const samples: [number, number][] = [];
    let idle = 0;
    const sampler = setInterval(() => {
      const now = face.now();
      if (now) samples.push([now.time, fromRest(now.vertices)]);
      else { idle++; samples.push([performance.now() / 1000, 0]); }
    }, 5);
    // Frame events between an interrupt and the next push would be frames of a cut utterance.
    let cut = false, stale = 0, moving = 0;
    const ends: string[] = [];
    const onFrame = (e: any) => { if (cut) stale++; else if (fromRest(e.detail.vertices) > 1e-3) moving++; };
    const onEnd = (e: any) => ends.push(e.detail.reason);
    face.addEventListener('frame', onFrame);
    face.addEventListener('end', onEnd);
    // First the mouth is moving (an answer under way) ...
    pushSpeech(0, 4);
    await new Promise<void>((ok) => { const t = setInterval(() => { if (moving >= 3) { clearInterval(t); ok(); } }, 5); });
    // ... then 20 interrupts in 5 s, each after a burst of new speech.
    const interrupts: number[] = [];
    const pushes: number[] = [];
    const t0 = performance.now();
    for (let k = 0; k < 20; k++) {
      if (k > 0) { cut = false; pushes[k] = performance.now() / 1000; pushSpeech(0.25 * k, 0.5); }
      await new Promise((ok) => setTimeout(ok, Math.max(0, t0 + 250 * k - performance.now())));
      interrupts.push(performance.now() / 1000);
      face.interrupt();
      cut = true;
    }
    const spanMs = performance.now() - t0;
    // Watch the face for a while after the last one: late frames of the cut streams arrive meanwhile.
    await new Promise((ok) => setTimeout(ok, 1500));
    clearInterval(sampler);
    const onScreen = fromRest(face.renderer.currentVertices());
    face.removeEventListener('frame', onFrame);
    face.removeEventListener('end', onEnd);
    const last = interrupts.at(-1)!;
    const first = interrupts[0];
    // From 200 ms after each interrupt until the next utterance's first frame is due (pushDelay
    // after its first chunk; on a quiet machine each burst is cut before that), the face is at rest.
    const delay = face.pushDelay;
    const settled = samples.filter(([t]) => interrupts.some((at, k) => t >= at + 0.2 && (k === 19 || t < pushes[k + 1] + delay))).map(([, d]) => d);
    const afterLast = samples.filter(([t]) => t >= last + 0.2).map(([, d]) => d);
    const atFirst = samples.filter(([t]) => t < first).map(([, d]) => d).at(-1) ?? 0;

    // The next answer.
    const next = await utterance(whole);
    return {
      spanMs, idle, onScreen, longestCycle: Math.max(...interrupts.slice(1).map((t, k) => t - pushes[k + 1])), stale, ends, atFirst, settledMax: Math.max(...settled), settledCount: settled.length, afterLastMax: Math.max(...afterLast), afterLastCount: afterLast.length,
      reference: reference.frames.slice(0, 60), next: next.frames.slice(0, 60), nextEnd: next.end, nextT0: next.t0, pushDelay: face.pushDelay, errors: w.live.errors,
    };
  }, lip);
  console.log(`20 interrupts in ${r.spanMs.toFixed(0)} ms (longest from a burst to its interrupt ${(r.longestCycle * 1000).toFixed(0)} ms); lips ${(r.atFirst * 1000).toFixed(2)} mm from rest at the first; ${r.idle} idle samples; afterwards at most ${(r.settledMax * 1000).toFixed(4)} mm over ${r.settledCount} samples (${r.afterLastCount} after the last); ${r.stale} stale frames`);
  expect(r.errors).toEqual([]);
  expect(r.atFirst).toBeGreaterThan(1e-3); // the first interrupt cut a moving mouth
  expect(r.ends).toEqual(Array(20).fill('interrupted'));
  expect(r.stale).toBe(0);
  expect(r.settledCount).toBeGreaterThan(10);
  expect(r.afterLastCount).toBeGreaterThan(10);
  expect(r.settledMax).toBeLessThan(1e-5); // at the template's neutral pose (0.01 mm)
  expect(r.afterLastMax).toBeLessThan(1e-5);
  expect(r.onScreen).toBeLessThan(1e-5); // and that is what is drawn
  // The next utterance: its frames are those of its own audio from the neutral face, frame for frame.
  expect(r.nextEnd.reason).toBe('ended');
  expect(r.next.map((f) => f.index)).toEqual(r.reference.map((f) => f.index));
  let diff = 0;
  r.next.forEach((f, k) => f.lips.forEach((x, j) => { diff = Math.max(diff, Math.abs(x - r.reference[k].lips[j])); }));
  expect(diff).toBeLessThan(1e-5);
  // On its own clock: frame n not before pushDelay + n / fps after its first chunk.
  expect(r.next.filter((f) => f.at < r.nextT0 + r.pushDelay + f.index / m.fps - 0.02).map((f) => f.index)).toEqual([]);
});

test('100 interrupts of pushed and of attached audio: no error events, no AudioContext or worker stream left open', async ({ page }) => {
  test.setTimeout(240_000);
  await openFace(page, base);
  const r = await page.evaluate(async () => {
    const w = window as any;
    const face = w.face;
    const live = w.live;
    const pcm: Int16Array = await w.loadPcm('/fixtures/speech_48k.wav');
    const rate = 48000, chunk = rate / 50;
    const open = () => live.workerStarts - live.workerStops - live.workerDone;
    const tick = (ms: number) => new Promise((ok) => setTimeout(ok, ms));
    const before = { contexts: live.contexts, streams: open() };
    const tStart = performance.now();
    // Pushed: a few chunks of speech, then cut; 100 times.
    for (let k = 0; k < 100; k++) {
      const at = (k * 7 * chunk) % (pcm.length - 5 * chunk);
      for (let i = 0; i < 5; i++) face.push(pcm.subarray(at + i * chunk, at + (i + 1) * chunk), rate);
      await tick(10);
      face.interrupt();
    }
    await tick(500);
    const afterPush = { contexts: live.contexts, streams: open(), playing: face.playing };
    const pushMs = performance.now() - tStart;
    // Attached: the page's own AudioContext plays the sentence in a loop; the face taps its node.
    const ctx = new AudioContext({ sampleRate: rate });
    const buffer = ctx.createBuffer(1, pcm.length, rate);
    buffer.copyToChannel(Float32Array.from(pcm, (x) => x / 32768), 0);
    const src = ctx.createBufferSource();
    src.buffer = buffer;
    src.loop = true;
    src.start();
    await ctx.resume();
    const contextsWithPage = live.contexts;
    await face.attach(src);
    let frames = 0;
    face.addEventListener('frame', () => frames++);
    for (let k = 0; k < 100; k++) {
      await tick(20);
      face.interrupt();
    }
    const whileAttached = { contexts: live.contexts, streams: open(), playing: face.playing };
    const attachMs = performance.now() - tStart - pushMs;
    // Still listening: frames of the sound after the last interrupt come.
    const t0 = performance.now();
    while (frames < 16 && performance.now() - t0 < 60_000) await tick(50);
    const framesAfter = frames;
    face.stop();
    await tick(300);
    const after = { contexts: live.contexts, streams: open() };
    src.stop();
    await ctx.close();
    return { before, afterPush, contextsWithPage, whileAttached, framesAfter, after, starts: live.workerStarts, errors: live.errors, pushMs, attachMs, framesMs: performance.now() - tStart - pushMs - attachMs };
  });
  console.log(`100 pushed interrupts in ${(r.pushMs / 1000).toFixed(1)} s, 100 attached in ${(r.attachMs / 1000).toFixed(1)} s, then ${r.framesAfter} frames in ${(r.framesMs / 1000).toFixed(1)} s; ${r.starts} worker streams started, open at the end: ${r.after.streams}`);
  expect(r.errors).toEqual([]);
  expect(r.starts).toBeGreaterThanOrEqual(200); // every utterance was a worker stream of its own
  // Pushed audio makes no AudioContext; every cut stream was closed.
  expect(r.afterPush).toEqual({ contexts: r.before.contexts, streams: r.before.streams, playing: null });
  // An attached node is tapped in the page's own context: no context of the face's; one stream open.
  expect(r.whileAttached).toEqual({ contexts: r.contextsWithPage, streams: r.before.streams + 1, playing: 'attach' });
  expect(r.framesAfter).toBeGreaterThanOrEqual(16);
  expect(r.after).toEqual({ contexts: r.contextsWithPage, streams: r.before.streams });
});
