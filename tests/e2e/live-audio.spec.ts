import { expect, test } from '@playwright/test';
import type { Server } from 'node:http';
import { chromiumArgs } from '../../playwright.config';
import { fakeDevice, manifestJson } from './helpers';
import { openFace, startLibraryServer } from './live-page';

// Audio the page already has drives the face: PCM chunks pushed as they arrive (a voice agent's
// stream), and a WebRTC track (a call). Chromium's fake capture device plays the espeak-ng
// sentence (looped) as the microphone that the WebRTC sender sends.
test.use({ launchOptions: { executablePath: process.env.CHROMIUM_PATH ?? '/usr/bin/chromium', args: [...chromiumArgs, ...fakeDevice, '--use-fake-ui-for-media-stream'] } });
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

test('push() of a speech file in 20 ms Int16 chunks at 48 kHz animates it, frame n at sample n * rate / fps, and end() ends it', async ({ page }) => {
  test.setTimeout(150_000);
  await openFace(page, base);
  const r = await page.evaluate(async (lip) => {
    const face = (window as any).face;
    // The sentence's 16-bit samples, straight from the WAV's data chunk.
    const bytes = await (await fetch('/fixtures/speech_48k.wav')).arrayBuffer();
    const view = new DataView(bytes);
    let o = 12, pcm = new Int16Array(0);
    while (o + 8 <= bytes.byteLength) {
      const id = String.fromCharCode(...new Uint8Array(bytes, o, 4)), size = view.getUint32(o + 4, true);
      if (id === 'data') { pcm = new Int16Array(bytes.slice(o + 8, o + 8 + size)); break; }
      o += 8 + size + (size & 1);
    }
    const rate = 48000, chunk = rate / 50;
    /** Every frame event of one run: index, page time it fired, lip positions. */
    const run = async (play: () => Promise<number>) => {
      const frames: { index: number; at: number; lips: number[] }[] = [];
      const onFrame = (e: any) => {
        const v = e.detail.vertices;
        frames.push({ index: e.detail.index, at: performance.now() / 1000, lips: lip.flatMap((i: number) => [v[3 * i], v[3 * i + 1], v[3 * i + 2]]) });
      };
      face.addEventListener('frame', onFrame);
      const ended = new Promise<any>((ok) => face.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
      const t0 = await play();
      const end = await ended;
      face.removeEventListener('frame', onFrame);
      return { frames, end, t0 };
    };
    // Pushed in real time, as a stream arrives: a 20 ms chunk every 20 ms.
    const live: any[] = [];
    face.addEventListener('live', (e: any) => live.push(e.detail));
    const pushed = await run(async () => {
      const t0 = performance.now() / 1000;
      const start = performance.now();
      for (let i = 0; i < pcm.length; i += chunk) {
        face.push(pcm.subarray(i, i + chunk), rate);
        const wait = start + ((i + chunk) / rate) * 1000 - performance.now();
        if (wait > 0) await new Promise((ok) => setTimeout(ok, wait));
      }
      face.end();
      return t0;
    });
    const info = { pushDelay: face.pushDelay, lookahead: face.lookahead.seconds, delayWhilePlaying: live.length ? live[0].latency : NaN, playingAfter: face.playing };
    // The same samples as a decoded buffer: the file path, whose frames are in sync with the sound.
    const file = await run(async () => { await face.playBuffer({ sampleRate: rate, samples: Float32Array.from(pcm, (x) => x / 32768) }); return 0; });
    return { pushed, file, info, live: live.slice(0, 3), samples: pcm.length };
  }, lip);

  const frameCount = Math.ceil((r.samples / 48000) * m.fps - 1e-9); // x^0 .. x^{T-1}
  const indices = r.pushed.frames.map((f) => f.index);
  console.log(`pushed: ${indices.length} frames, end ${JSON.stringify(r.pushed.end)}, ${JSON.stringify(r.info)}, first live ${JSON.stringify(r.live[0])}`);
  expect(r.pushed.end.reason).toBe('ended');
  // Every frame of the audio, once, in order (the last step's frames may run past its end: silence).
  expect(indices).toEqual(Array.from({ length: indices.length }, (_, i) => i + 1));
  expect(indices.length).toBeGreaterThanOrEqual(frameCount - 1);
  expect(indices.length).toBeLessThan(frameCount - 1 + m.windows.n_act);
  expect(r.info.pushDelay).toBeGreaterThanOrEqual(r.info.lookahead);
  expect(r.info.delayWhilePlaying).toBe(r.info.pushDelay);
  expect(r.info.playingAfter).toBeNull();
  // Frame n belongs to sample n * 48000 / fps of what was pushed: it is the file path's frame n,
  // from the same samples.
  expect(r.file.frames.map((f) => f.index)).toEqual(indices);
  let maxDiff = 0, motion = 0;
  const rest = r.pushed.frames[0].lips;
  r.pushed.frames.forEach((f, k) => {
    const g = r.file.frames[k].lips;
    for (let j = 0; j < f.lips.length; j++) maxDiff = Math.max(maxDiff, Math.abs(f.lips[j] - g[j]));
    for (let j = 0; j < f.lips.length; j += 3) motion = Math.max(motion, Math.hypot(f.lips[j] - rest[j], f.lips[j + 1] - rest[j + 1], f.lips[j + 2] - rest[j + 2]));
  });
  console.log(`pushed vs file frames: max lip difference ${maxDiff.toExponential(2)}, lip motion ${(motion * 1000).toFixed(2)} mm`);
  expect(maxDiff).toBeLessThan(1e-5);
  expect(motion).toBeGreaterThan(1e-3); // the lips moved by a millimetre or more
  // Shown on the pushed audio's clock: frame n is never shown before pushDelay + n / fps after
  // the first chunk (late is possible on a busy machine; early would be out of sync).
  const early = r.pushed.frames.filter((f) => f.at < r.pushed.t0 + r.info.pushDelay + f.index / m.fps - 0.02);
  expect(early.map((f) => f.index)).toEqual([]);
});
