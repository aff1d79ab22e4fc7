import { expect, test } from '@playwright/test';
import { createReadStream, existsSync, statSync } from 'node:fs';
import { createServer, type Server } from 'node:http';
import { resolve, sep } from 'node:path';
import { chromiumArgs } from '../../playwright.config';
import { fakeDevice, manifestJson, MODEL_DIR } from './helpers';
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
    const pcm: Int16Array = await (window as any).loadPcm('/fixtures/speech_48k.wav');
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

test('a WebRTC track (a call looped back in the page) drives the face through attach(); stop() lets go of it', async ({ page }) => {
  test.setTimeout(150_000);
  await openFace(page, base);
  const r = await page.evaluate(async (lip) => {
    const w = window as any;
    const face = w.face;
    const contextsBefore = w.live.contexts;
    // The sender: the (fake) microphone. The receiver: a second peer connection in the same page.
    const mic = await navigator.mediaDevices.getUserMedia({ audio: true });
    const a = new RTCPeerConnection(), b = new RTCPeerConnection();
    a.onicecandidate = (e) => { if (e.candidate) void b.addIceCandidate(e.candidate); };
    b.onicecandidate = (e) => { if (e.candidate) void a.addIceCandidate(e.candidate); };
    const remote = new Promise<MediaStreamTrack>((ok) => { b.ontrack = (e) => ok(e.track); });
    a.addTrack(mic.getAudioTracks()[0], mic);
    await a.setLocalDescription(await a.createOffer());
    await b.setRemoteDescription(a.localDescription!);
    await b.setLocalDescription(await b.createAnswer());
    await a.setRemoteDescription(b.localDescription!);
    const track = await remote;
    // As a call page does: the remote audio plays through an <audio> element of its own (muted
    // here: a test makes no sound). The face only listens.
    const audio = document.createElement('audio');
    audio.muted = true;
    audio.srcObject = new MediaStream([track]);
    await audio.play().catch(() => {});

    let frames = 0, motion = 0;
    let first: Float32Array | null = null;
    const live: any[] = [];
    face.addEventListener('frame', (e: any) => {
      frames++;
      const v = e.detail.vertices;
      first ??= v.slice();
      for (const i of lip) motion = Math.max(motion, Math.hypot(v[3 * i] - first![3 * i], v[3 * i + 1] - first![3 * i + 1], v[3 * i + 2] - first![3 * i + 2]));
    });
    face.addEventListener('live', (e: any) => live.push(e.detail));
    await face.attach(track);
    const playing = face.playing;
    const contextsWhile = w.live.contexts;
    await new Promise<void>((ok, fail) => {
      const t0 = performance.now();
      const t = setInterval(() => {
        if (frames >= 90) { clearInterval(t); ok(); }
        else if (performance.now() - t0 > 90_000) { clearInterval(t); fail(new Error(`only ${frames} frames in 90 s (connection ${b.connectionState})`)); }
      }, 50);
    });
    const inputDelay = face.inputDelay;
    const ended = new Promise<any>((ok) => face.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
    face.stop();
    const end = await ended;
    const framesAtStop = frames;
    await new Promise((ok) => setTimeout(ok, 1000));
    const result = {
      playing, frames, framesAfterStop: frames - framesAtStop, motion, end, inputDelay, last: live.at(-1), lookahead: face.lookahead.seconds,
      contextsBefore, contextsWhile, contextsAfter: w.live.contexts, trackState: track.readyState, errors: w.live.errors,
    };
    a.close(); b.close(); mic.getTracks().forEach((t) => t.stop());
    return result;
  }, lip);
  console.log(`WebRTC: ${r.frames} frames, lip motion ${(r.motion * 1000).toFixed(2)} mm, delay ${r.inputDelay.toFixed(3)} s, last live ${JSON.stringify(r.last)}`);
  expect(r.errors).toEqual([]);
  expect(r.playing).toBe('attach');
  expect(r.motion).toBeGreaterThan(0.5e-3); // half a millimetre or more of lip motion: it follows the speech
  // The delay reported is made of the look-ahead, the capture's buffering and this machine's compute.
  expect(r.last.source).toBe('attach');
  expect(r.inputDelay).toBe(r.last.latency);
  expect(r.last.lookahead).toBeCloseTo(r.lookahead, 6);
  expect(r.last.captureBuffer).toBeGreaterThan(0);
  expect(r.inputDelay).toBeGreaterThanOrEqual(r.last.lookahead + r.last.captureBuffer);
  // How far behind it runs depends on the machine's load: on a loaded 2-core machine the model runs
  // slower than real time and the delay grows with the session. The latency benchmark measures it.
  expect(r.end.reason).toBe('stopped');
  expect(r.framesAfterStop).toBeLessThanOrEqual(0);
  // The face's own capture context is closed again; the page's track is the page's (still live).
  expect(r.contextsWhile).toBe(r.contextsBefore + 1);
  expect(r.contextsAfter).toBe(r.contextsBefore);
  expect(r.trackState).toBe('live');
});

test('bad input to attach() and push() is a specific error with a code, as an error event and a rejection', async ({ page }) => {
  test.setTimeout(120_000);
  await openFace(page, base);
  const r = await page.evaluate(async () => {
    const w = window as any;
    const face = w.face;
    const events: string[] = [];
    face.addEventListener('error', (e: any) => events.push(e.detail.code));
    const outcome = async (fn: () => unknown) => {
      try { await fn(); return 'accepted'; } catch (e: any) { return `${e.name} ${e.code}: ${e.message}`; }
    };
    const ctx = new AudioContext();
    const ended = ctx.createMediaStreamDestination().stream.getAudioTracks()[0];
    ended.stop();
    const offline = new OfflineAudioContext(1, 128, 48000).createGain();
    const out: Record<string, string> = {
      text: await outcome(() => face.attach('speech.wav')),
      endedTrack: await outcome(() => face.attach(ended)),
      noAudio: await outcome(() => face.attach(new MediaStream())),
      offlineNode: await outcome(() => face.attach(offline)),
      bytes: await outcome(() => face.push(new Uint8Array(960), 48000)),
      rateNaN: await outcome(() => face.push(new Int16Array(960), NaN)),
      rateHuge: await outcome(() => face.push(new Int16Array(960), 1e9)),
      nan: await outcome(() => { const f = new Float32Array(960); f[5] = NaN; face.push(f, 48000); }),
      ok: await outcome(() => face.push(new Int16Array(960), 48000)),
      rateChange: await outcome(() => face.push(new Int16Array(441), 44100)),
    };
    face.interrupt();
    await ctx.close();
    return { out, events };
  });
  const { out } = r;
  expect(out.text).toBe('FacePolicyError audio-unsupported: attach() takes a MediaStream, a MediaStreamTrack or an AudioNode, not a string. For PCM samples use push(chunk, sampleRate).');
  expect(out.endedTrack).toMatch(/^FacePolicyError audio-unsupported: attach\(\) was given an audio track that has ended/);
  expect(out.noAudio).toMatch(/^FacePolicyError audio-unsupported: attach\(\) was given a MediaStream without an audio track/);
  expect(out.offlineNode).toMatch(/^FacePolicyError audio-unsupported: attach\(\) was given a node of an OfflineAudioContext/);
  expect(out.bytes).toMatch(/^FacePolicyError audio-unsupported: push\(\) chunk 1: the chunk is Uint8Array; give mono samples as a Float32Array/);
  expect(out.rateNaN).toMatch(/^FacePolicyError audio-unsupported: push\(\) chunk 1: the sample rate is NaN; it must be/);
  expect(out.rateHuge).toMatch(/^FacePolicyError audio-unsupported: push\(\) chunk 1: the sample rate is 1000000000;/);
  expect(out.nan).toMatch(/^FacePolicyError audio-corrupt: push\(\) chunk 1: sample 5 is NaN\./);
  expect(out.ok).toBe('accepted');
  expect(out.rateChange).toMatch(/^FacePolicyError audio-unsupported: push\(\) chunk 2 is at 44100 Hz, the utterance so far at 48000 Hz/);
  // Each refusal was an error event too, with the same code.
  expect(r.events).toEqual(['audio-unsupported', 'audio-unsupported', 'audio-unsupported', 'audio-unsupported', 'audio-unsupported', 'audio-unsupported', 'audio-unsupported', 'audio-corrupt', 'audio-unsupported']);
});

/** The model folder on another origin, with the CORS header a CDN would send. */
function corsModelServer(): Promise<{ server: Server; url: string }> {
  const root = resolve(MODEL_DIR, '..');
  const server = createServer((req, res) => {
    const file = resolve(root, decodeURIComponent((req.url ?? '/').split('?')[0]).replace(/^\/models\//, ''));
    if (!file.startsWith(root + sep) || !existsSync(file) || !statSync(file).isFile()) return void res.writeHead(404).end();
    res.writeHead(200, { 'Access-Control-Allow-Origin': '*', 'Content-Length': String(statSync(file).size), 'Content-Type': 'application/octet-stream' });
    createReadStream(file).pipe(res);
  });
  return new Promise((ok) => server.listen(0, '127.0.0.1', () => ok({ server, url: `http://127.0.0.1:${(server.address() as { port: number }).port}` })));
}

test('the element: allow-cross-origin set after it connected applies to the next load; push(), end() and interrupt() on <face-policy>', async ({ page }) => {
  test.setTimeout(150_000);
  const models = await corsModelServer();
  const lib = await startLibraryServer({ csp: `default-src 'self'; script-src 'self' 'wasm-unsafe-eval'; style-src 'self'; connect-src 'self' ${models.url}; object-src 'none'` });
  try {
    await page.goto(`${lib.url}/blank/`);
    const r = await page.evaluate(async (modelUrl) => {
      const { defineFacePolicyElement } = await import('/dist-lib/facepolicy.js' as string);
      defineFacePolicyElement();
      const el = document.createElement('face-policy') as any;
      el.textures = 'plain';
      document.body.append(el);
      const next = (type: string) => new Promise<any>((ok) => el.addEventListener(type, (e: any) => ok(e.detail), { once: true }));
      // Connected without the attribute: a model folder on another origin is refused.
      let error = next('error');
      el.model = modelUrl;
      const refused = await error;
      // The property set now, the next load takes it.
      el.allowCrossOrigin = true;
      const ready = next('ready');
      await el.load();
      const loaded = await ready;
      // Pushed audio on the element: a vowel-like buzz, 20 ms chunks at 24 kHz.
      const rate = 24000;
      const frames: number[] = [];
      el.addEventListener('frame', (e: any) => frames.push(e.detail.index));
      const ended = next('end');
      for (let c = 0; c < 50; c++) {
        const chunk = new Float32Array(rate / 50);
        for (let i = 0; i < chunk.length; i++) { const n = c * chunk.length + i; chunk[i] = 0.3 * Math.sign(Math.sin((2 * Math.PI * 140 * n) / rate)); }
        el.push(chunk, rate);
      }
      const delays = { inputDelay: el.inputDelay, pushDelay: el.pushDelay, lookahead: loaded.lookahead, readyPushDelay: loaded.pushDelay };
      el.end();
      const end = await ended;
      el.push(new Int16Array(480), rate);
      const cut = next('end');
      el.interrupt();
      const interrupted = await cut;
      // Off again: the next load refuses it again.
      el.allowCrossOrigin = false;
      error = next('error');
      await el.load().catch(() => {});
      const refusedAgain = await error;
      return { refused, loaded, frames, end, delays, interrupted, refusedAgain };
    }, `${models.url}/models/default/`);
    expect(r.refused.code).toBe('model-load-failed');
    expect(r.refused.message).toContain('is on another origin');
    expect(r.loaded.model).toBeTruthy();
    expect(r.end.reason).toBe('ended');
    expect(r.frames.slice(0, 29)).toEqual(Array.from({ length: 29 }, (_, i) => i + 1)); // 1 s of audio: 30 frames
    expect(r.delays.inputDelay).toBe(r.delays.pushDelay);
    expect(r.delays.readyPushDelay).toBe(r.delays.pushDelay);
    expect(r.delays.pushDelay).toBeGreaterThan(r.delays.lookahead);
    expect(r.interrupted.reason).toBe('interrupted');
    expect(r.refusedAgain.message).toContain('is on another origin');
  } finally {
    lib.server.close();
    models.server.close();
  }
});
