import { chromium, expect, test, type Page } from '@playwright/test';
import { execFileSync } from 'node:child_process';
import { existsSync, mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { resolve } from 'node:path';
import type { Server } from 'node:http';
// @ts-expect-error plain JavaScript module without declarations
import { serve } from '../../examples/serve.mjs';
import { chromiumArgs } from '../../playwright.config';
import { FIXTURES, fakeDevice, fixture, manifestJson, readPcm16 } from './helpers';

// The library as users get it: dist-lib/ built here, the example page served by examples/serve.mjs
// with the strict Content-Security-Policy (no 'unsafe-eval', no 'unsafe-inline') on every response,
// once cross-origin isolated (COOP/COEP) and once not.
const servers: { server: Server; url: string }[] = [];
let isolated = '';
let plain = '';

test.beforeAll(async () => {
  test.setTimeout(120_000);
  execFileSync('npm', ['run', '--silent', 'build:lib'], { cwd: resolve(import.meta.dirname, '../..'), stdio: 'inherit' });
  // /cdn/ stands for another place the runtime files (ort/, basis/) are served from.
  const mounts = { '/fixtures/': FIXTURES, '/cdn/': resolve(import.meta.dirname, '../../dist-lib') };
  const a = await serve({ port: 0, isolate: true, mounts });
  const b = await serve({ port: 0, isolate: false, mounts });
  servers.push(a, b);
  isolated = a.url;
  plain = b.url;
});

test.afterAll(() => {
  for (const { server } of servers) server.close();
});

// Software WebGL on a busy 2-core machine: smaller canvases draw faster.
test.use({ viewport: { width: 1100, height: 520 } });

/** Records Content-Security-Policy violations of the page, and of its workers' consoles. */
async function watchCsp(page: Page): Promise<string[]> {
  const seen: string[] = [];
  await page.addInitScript(() => {
    (window as any).__globals = Object.keys(window);
    (window as any).__csp = [];
    document.addEventListener('securitypolicyviolation', (e) => (window as any).__csp.push(`${e.violatedDirective} ${e.blockedURI}`));
  });
  const note = (text: string) => { if (/Content Security Policy|unsafe-eval/i.test(text)) seen.push(text); };
  page.on('console', (m) => note(m.text()));
  page.on('pageerror', (e) => note(e.message));
  return seen;
}

async function violations(page: Page, fromConsole: string[]): Promise<string[]> {
  return [...fromConsole, ...(await page.evaluate(() => (window as any).__csp as string[]))];
}

/** Waits until the faces are ready, then plays `sources` on them at once and collects what they fire. */
async function playFaces(page: Page, sources: Record<string, string>) {
  await page.waitForFunction((ids) => ids.every((id) => (window as any).faces?.[id]?.player?.ready), Object.keys(sources), { timeout: 90_000 });
  const lip: number[] = manifestJson().regions.lip;
  return page.evaluate(async ({ sources, lip }) => {
    const w = window as any;
    const runs = Object.entries(sources).map(([id, src]) => {
      const face = w.faces[id];
      const stats = { id, indices: [] as number[], maxMotion: 0, maxJaw: 0, avatarJaw: 0, arkitFrames: 0, end: null as any, errors: [] as string[], signature: [] as number[] };
      let first: Float32Array | null = null; // motion is measured from the first frame
      face.addEventListener('frame', (e: any) => {
        const { index, vertices, arkitWeights } = e.detail;
        stats.indices.push(index);
        first ??= vertices;
        let m = 0; // the lip vertex that moved most
        for (const i of lip) { const k = 3 * i; m = Math.max(m, Math.hypot(vertices[k] - first![k], vertices[k + 1] - first![k + 1], vertices[k + 2] - first![k + 2])); }
        stats.maxMotion = Math.max(stats.maxMotion, m);
        // A cheap fingerprint of the animation: the mean y of all vertices, every 10th frame.
        if (index % 10 === 0) stats.signature.push(vertices.filter((_: number, k: number) => k % 3 === 1).reduce((a: number, b: number) => a + b, 0));
        if (arkitWeights) {
          stats.arkitFrames++;
          stats.maxJaw = Math.max(stats.maxJaw, arkitWeights[24]); // jawOpen
          stats.avatarJaw = Math.max(stats.avatarJaw, w.avatar.weight('jawOpen'));
        }
      });
      face.addEventListener('error', (e: any) => stats.errors.push(`${e.detail.code}: ${e.detail.message}`));
      const ended = new Promise<void>((ok) => face.addEventListener('end', (e: any) => { stats.end = e.detail; ok(); }, { once: true }));
      return face.playUrl(src).then(() => ended).then(() => stats);
    });
    return Promise.all(runs);
  }, { sources, lip });
}

test('two faces on the example page play their own audio through one worker, under a strict CSP', async ({ page }) => {
  test.setTimeout(90_000);
  const csp = await watchCsp(page);
  const workers: string[] = [];
  page.on('worker', (w) => workers.push(w.url()));
  const modelFiles: string[] = [];
  page.on('request', (r) => { if (r.url().includes('/models/default/')) modelFiles.push(new URL(r.url()).pathname); });
  await page.goto(`${isolated}/examples/two-faces/`);
  const runs = await playFaces(page, { a: '/fixtures/speech_22k.wav', b: '/fixtures/silence_then_speech.wav' });
  expect(await page.evaluate(() => crossOriginIsolated)).toBe(true);

  for (const run of runs) {
    const audio = readPcm16(fixture(run.id === 'a' ? 'speech_22k.wav' : 'silence_then_speech.wav'));
    const seconds = audio.samples.length / audio.rate;
    console.log(`face ${run.id}: ${run.indices.length} frames, up to ${Math.max(...run.indices)}, lip motion ${(run.maxMotion * 1000).toFixed(2)} mm, jawOpen ≤ ${run.maxJaw.toFixed(2)}, end ${JSON.stringify(run.end)}`);
    expect(run.errors).toEqual([]);
    expect(run.end.reason).toBe('ended');
    // Every frame of the file, in order, each once (frame k belongs to k / 30 s).
    const n = Math.ceil(seconds * 30) - 1;
    expect(run.indices.slice(0, n)).toEqual(Array.from({ length: n }, (_, i) => i + 1));
    expect(run.maxMotion).toBeGreaterThan(1e-3); // the lips moved by a millimetre or more
  }
  // Each face followed its own audio, not the other's.
  const [a, b] = runs;
  expect(a.signature.slice(0, 10)).not.toEqual(b.signature.slice(0, 10));
  // Face B solved ARKit weights for every frame, and the third head was posed by them.
  expect(b.arkitFrames).toBe(b.indices.length);
  expect(a.arkitFrames).toBe(0);
  expect(b.maxJaw).toBeGreaterThan(0.05);
  expect(b.avatarJaw).toBeCloseTo(b.maxJaw, 5);

  // One model download and one inference worker for both faces (the third head loads the template itself).
  const fetched = (name: string) => modelFiles.filter((f) => f.endsWith(name)).length;
  for (const f of ['manifest.json', 'audio_encoder.onnx', 'perception.onnx', 'denoiser.onnx']) expect(fetched(f), f).toBe(1);
  expect(workers.filter((u) => u.includes('inference.worker'))).toHaveLength(1);
  expect(await violations(page, csp)).toEqual([]);
  // The library added no globals: the only new ones are the example page's own.
  const added = await page.evaluate(() => Object.keys(window).filter((k) => !(window as any).__globals.includes(k) && !k.startsWith('__')));
  expect(added.sort()).toEqual(['avatar', 'faces']);
  expect(await page.evaluate(() => '__THREE__' in window)).toBe(false);

  // The last face to go terminates the shared worker.
  const worker = page.workers().find((w) => w.url().includes('inference.worker'))!;
  const closed = new Promise<void>((ok) => worker.once('close', () => ok()));
  await page.evaluate(() => { const f = (window as any).faces; f.a.remove(); f.b.remove(); });
  await closed;

  // WASM threads under the same policy: onnxruntime-web's pthread workers load its same-origin glue.
  // The worker leaves one core to the page (core/threads.ts), so the test machine's two cores would
  // give one thread: the page is told it has four.
  const cdp = await page.context().newCDPSession(page);
  await cdp.send('Emulation.setHardwareConcurrencyOverride', { hardwareConcurrency: 4 });
  const threaded = await page.evaluate(async () => {
    const el = document.createElement('face-policy');
    for (const [k, v] of Object.entries({ model: '/models/default/', textures: 'plain', threads: '2' })) el.setAttribute(k, v);
    document.body.append(el);
    await new Promise((ok, fail) => {
      el.addEventListener('ready', ok, { once: true });
      el.addEventListener('error', (e: any) => fail(new Error(e.detail.message)), { once: true });
    });
    return (el as any).player.backend;
  });
  expect(threaded.threads).toBe(2);
  expect(page.workers().some((w) => w.url().endsWith('/dist-lib/ort/ort-wasm-simd-threaded.mjs'))).toBe(true);
  expect(await violations(page, csp)).toEqual([]);
});

test('without cross-origin isolation the face runs single-threaded WASM and still animates', async ({ page }) => {
  test.setTimeout(90_000);
  const csp = await watchCsp(page);
  await page.goto(`${plain}/examples/two-faces/`);
  const [run] = await playFaces(page, { a: '/fixtures/speech_22k.wav' });
  const env = await page.evaluate(() => ({
    isolated: crossOriginIsolated,
    sab: typeof SharedArrayBuffer,
    backend: (window as any).faces.a.player.backend,
  }));
  expect(env.isolated).toBe(false);
  expect(env.sab).toBe('undefined');
  expect(env.backend.backend).toBe('wasm');
  expect(env.backend.threads).toBe(1);
  expect(run.errors).toEqual([]);
  expect(run.end.reason).toBe('ended');
  expect(run.indices.length).toBeGreaterThan(150);
  expect(run.maxMotion).toBeGreaterThan(1e-3); // the lips moved by a millimetre or more

  // What face A played leaves the page as a frames file, a glTF and a WebM with its sound.
  const exported = await page.evaluate(async () => {
    const lib = await import('/dist-lib/facepolicy.js' as string);
    const face = (window as any).faces.a;
    const frames = lib.decodeFramesFile(await face.exportFrames().arrayBuffer());
    const glb = new Uint8Array(await (await face.exportGltf()).arrayBuffer());
    const video = await face.recordWebM();
    return {
      frameCount: frames.header.frame_count, names: frames.header.arkit_names?.length ?? 0,
      glbMagic: String.fromCharCode(...glb.slice(0, 4)), glbBytes: glb.length,
      videoType: video.mimeType, videoBytes: video.blob.size,
    };
  });
  expect(exported.frameCount).toBe(run.end.frames);
  expect(exported.names).toBe(52);
  expect(exported.glbMagic).toBe('glTF');
  expect(exported.videoType).toContain('video/webm');
  expect(exported.videoBytes).toBeGreaterThan(10_000);

  // Failures reach the page as `error` events with a message that says what is wrong, and show in
  // the element's status line.
  const failures = await page.evaluate(async () => {
    const next = (el: Element) => new Promise<any>((ok) => el.addEventListener('error', (e: any) => ok(e.detail), { once: true }));
    const bad = document.createElement('face-policy');
    bad.setAttribute('model', '/models/missing/');
    const modelError = next(bad);
    document.body.append(bad);
    const model = await modelError;
    const status = bad.shadowRoot!.querySelector('[part=status]')!.textContent;
    const face = (window as any).faces.a;
    const audioError = next(face);
    await face.playUrl('/fixtures/no-such-file.wav').catch(() => {});
    return { model, status, audio: await audioError };
  });
  expect(failures.model.code).toBe('model-load-failed');
  expect(failures.model.message).toContain('/models/missing/manifest.json: HTTP 404');
  expect(failures.status).toBe(failures.model.message);
  expect(failures.audio.code).toBe('audio-corrupt');
  expect(failures.audio.message).toContain('no-such-file.wav: HTTP 404');

  // The JS API without the element: createFace into a container, playBuffer with decoded samples,
  // onnxruntime-web's files from another assets URL.
  const requests: string[] = [];
  page.on('request', (r) => requests.push(new URL(r.url()).pathname));
  const api = await page.evaluate(async () => {
    const lib = await import('/dist-lib/facepolicy.js' as string);
    const box = document.createElement('div');
    box.style.width = box.style.height = '200px';
    document.body.append(box);
    const face = lib.createFace(box, { model: '/models/default/', textures: 'plain', ddimSteps: 1, assetsBase: '/cdn/' });
    await face.loaded();
    const workersWhilePlaying = lib.sharedWorkerCount();
    const rate = 16000, samples = new Float32Array(rate); // 1 s: a vowel-like buzz
    for (let i = 0; i < samples.length; i++) samples[i] = 0.3 * Math.sign(Math.sin((2 * Math.PI * 140 * i) / rate)) * Math.sin((Math.PI * i) / rate);
    const frames: number[] = [];
    face.addEventListener('frame', (e: any) => frames.push(e.detail.index));
    const ended = new Promise<any>((ok) => face.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
    await face.playBuffer({ sampleRate: rate, samples });
    const end = await ended;
    const canvases = box.querySelectorAll('canvas').length;
    face.dispose();
    return { end, frames, canvases, after: box.querySelectorAll('canvas').length, workersWhilePlaying, workers: lib.sharedWorkerCount() };
  });
  expect(api.end.reason).toBe('ended');
  expect(api.frames.slice(0, 29)).toEqual(Array.from({ length: 29 }, (_, i) => i + 1));
  expect([api.canvases, api.after]).toEqual([1, 0]);
  // Another assets URL is another worker (face A keeps its own), let go of on dispose.
  expect([api.workersWhilePlaying, api.workers]).toEqual([2, 1]);
  expect(requests).toContain('/cdn/ort/ort-wasm-simd-threaded.wasm');
  expect(await violations(page, csp)).toEqual([]);
});

test('the element as frameworks use it: properties reflect attributes, progress is a fraction ending at 1, errors carry a code', async ({ page }) => {
  test.setTimeout(90_000);
  // Every <face-policy>'s progress and ready, in order, from the first byte (a capture listener sees non-bubbling events).
  await page.addInitScript(() => {
    const seen: any[] = ((window as any).__loads = []);
    for (const type of ['progress', 'ready']) {
      window.addEventListener(type, (e: any) => {
        if (e.target?.tagName === 'FACE-POLICY') seen.push({ id: e.target.id, type, detail: type === 'progress' ? e.detail : null });
      }, true);
    }
  });
  await page.goto(`${plain}/examples/two-faces/`);
  await page.waitForFunction(() => ['a', 'b'].every((id) => (window as any).faces?.[id]?.player?.ready), null, { timeout: 90_000 });
  const loads: { id: string; type: string; detail: any }[] = await page.evaluate(() => (window as any).__loads);
  for (const id of ['a', 'b']) {
    const events = loads.filter((e) => e.id === id);
    const fractions = events.filter((e) => e.type === 'progress').map((e) => e.detail.fraction as number);
    console.log(`face ${id}: ${fractions.length} progress events, fractions ${fractions.slice(0, 3).map((f) => f.toFixed(3))} … ${fractions.slice(-2)}`);
    expect(fractions.length).toBeGreaterThan(0);
    for (let i = 1; i < fractions.length; i++) expect(fractions[i]).toBeGreaterThanOrEqual(fractions[i - 1]);
    expect(fractions.every((f) => f >= 0 && f <= 1)).toBe(true);
    expect(fractions.filter((f) => f === 1)).toHaveLength(1); // exactly 1 once, last, just before ready
    expect(events.at(-2)!.detail.fraction).toBe(1);
    expect(events.at(-1)!.type).toBe('ready');
    for (const e of events.filter((e) => e.type === 'progress')) expect(e.detail).toEqual(expect.objectContaining({ loaded: expect.any(Number), total: expect.any(Number), file: expect.any(String) }));
  }
  // Face A downloaded the model (B shared it): its byte counts reach the model's size.
  const last = loads.filter((e) => e.id === 'a' && e.type === 'progress').at(-1)!.detail;
  expect(last.loaded).toBeGreaterThan(1e6);
  expect(last.loaded).toBe(last.total);

  const r = await page.evaluate(async () => {
    const a = (window as any).faces.a;
    const out: Record<string, any> = {};
    const within = <T,>(p: Promise<T>, what: string) => Promise.race([p, new Promise<T>((_, fail) => setTimeout(() => fail(new Error(`no ${what} within 20 s`)), 20_000))]);
    a.ddimSteps = 3;
    out.ddimAttr = a.getAttribute('ddim-steps');
    out.playerSteps = a.player.ddimSteps;
    a.setAttribute('steps', '2'); // the old name: ddim-steps still wins
    out.afterAlias = [a.ddimSteps, a.player.ddimSteps];
    a.ddimSteps = null;
    out.removed = [a.hasAttribute('ddim-steps'), a.hasAttribute('steps'), a.player.ddimSteps];
    out.defaultSteps = a.player.manifest.scheduler.ddim_steps;
    a.cameraYaw = 20;
    a.arkit = true;
    out.attrs = [a.getAttribute('camera-yaw'), a.getAttribute('arkit'), a.backend, a.textures, a.model];
    a.arkit = false;
    out.arkitOff = a.hasAttribute('arkit');
    // A step count the model lacks: an error event with a code.
    const error = new Promise<any>((ok) => a.addEventListener('error', (e: any) => ok(e.detail), { once: true }));
    a.ddimSteps = 99;
    out.error = await within(error, 'error event for ddimSteps = 99');
    a.ddimSteps = null;
    // A model folder that is not there, set as a property.
    const bad = document.createElement('face-policy');
    const failed = new Promise<any>((ok) => bad.addEventListener('error', (e: any) => ok(e.detail), { once: true }));
    document.body.append(bad);
    bad.model = '/models/missing/';
    out.modelError = await within(failed, 'error event for a missing model');
    bad.remove();
    return out;
  });
  expect(r.ddimAttr).toBe('3');
  expect(r.playerSteps).toBe(3);
  expect(r.afterAlias).toEqual([3, 3]);
  expect(r.removed).toEqual([false, false, r.defaultSteps]); // back to the model's default
  expect(r.attrs).toEqual(['20', '', 'auto', 'plain', '../../models/default/']);
  expect(r.arkitOff).toBe(false);
  expect(r.error).toEqual({ code: 'inference-failed', message: expect.stringContaining('not 99') });
  expect(r.modelError.code).toBe('model-load-failed');
  expect(r.modelError.message).toContain('/models/missing/manifest.json: HTTP 404');
});

test('startMic drives an embedded face live; stop ends it and keeps the sound for export', async () => {
  test.setTimeout(60_000);
  // A browser of its own: Chromium's fake capture device plays the espeak-ng sentence as the microphone.
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM_PATH ?? '/usr/bin/chromium',
    args: [...chromiumArgs, ...fakeDevice, '--use-fake-ui-for-media-stream'],
  });
  try {
    const page = await browser.newPage({ viewport: { width: 1100, height: 520 } });
    const csp = await watchCsp(page);
    await page.goto(`${isolated}/examples/two-faces/`);
    await page.waitForFunction(() => (window as any).faces?.a?.player?.ready, null, { timeout: 90_000 });
    const lip: number[] = manifestJson().regions.lip;
    const r = await page.evaluate(async (lip) => {
      const face = (window as any).faces.a;
      let frames = 0, first: Float32Array | null = null, motion = 0;
      face.addEventListener('frame', (e: any) => {
        frames++;
        const v = e.detail.vertices;
        first ??= v;
        for (const i of lip) motion = Math.max(motion, Math.hypot(v[3 * i] - first![3 * i], v[3 * i + 1] - first![3 * i + 1], v[3 * i + 2] - first![3 * i + 2]));
      });
      const ended = new Promise<any>((ok) => face.addEventListener('end', (e: any) => ok(e.detail), { once: true }));
      await face.startMic();
      const playing = face.player.playing;
      await new Promise<void>((ok) => { const t = setInterval(() => { if (frames >= 60) { clearInterval(t); ok(); } }, 50); });
      face.stop();
      const end = await ended;
      const rec = face.player.recorded;
      return { playing, frames, motion, end, audioSeconds: rec.audio.channels[0].length / rec.audio.sampleRate, recorded: rec.frameCount };
    }, lip);
    expect(r.playing).toBe('mic');
    expect(r.end.reason).toBe('stopped');
    expect(r.frames).toBeGreaterThanOrEqual(60);
    expect(r.motion).toBeGreaterThan(0.5e-3); // half a millimetre or more of lip motion
    // The captured sound is kept with the frames: at least as long as the frames shown.
    expect(r.audioSeconds).toBeGreaterThan(r.frames / 30);
    expect(r.recorded).toBeGreaterThanOrEqual(r.frames);
    expect(await violations(page, csp)).toEqual([]);
  } finally {
    await browser.close();
  }
});

test('the package exports resolve to the built library and its declarations', () => {
  const root = resolve(import.meta.dirname, '../..');
  const pkg = JSON.parse(readFileSync(resolve(root, 'package.json'), 'utf8'));
  for (const [entry, target] of Object.entries(pkg.exports as Record<string, string | { types: string; import: string }>)) {
    if (typeof target === 'string') continue; // ./package.json, ./assets/*
    expect(existsSync(resolve(root, target.import)), `${entry} → ${target.import}`).toBe(true);
    expect(existsSync(resolve(root, target.types)), `${entry} → ${target.types}`).toBe(true);
  }
  const types = readFileSync(resolve(root, pkg.types), 'utf8');
  for (const name of ['createFace', 'FacePolicyElement', 'defineFacePolicyElement', 'FacePlayer', 'ArkitAvatar', 'FaceEventMap']) expect(types).toContain(name);
  // A strict TypeScript consumer importing the package by name gets typed events and options.
  const dir = test.info().outputPath('consumer'); // inside the repository: 'facepolicy' resolves to it
  mkdirSync(dir, { recursive: true });
  writeFileSync(resolve(dir, 'index.ts'), [
    "import { createFace, defineFacePolicyElement, type FrameDetail } from 'facepolicy';",
    "import 'facepolicy/element';",
    'defineFacePolicyElement();',
    "const el = document.querySelector('face-policy')!;",
    "el.addEventListener('frame', (e) => { const d: FrameDetail = e.detail; console.log(d.index, d.arkitWeights?.length); });",
    "const face = createFace(document.body, { model: '/m/', arkit: true, textures: 'plain', ddimSteps: 2 });",
    "face.addEventListener('end', (e) => console.log(e.detail.reason, e.detail.stalls.toFixed(0)));",
    "void face.playUrl('x.wav').then(() => face.exportGltf()).then((b: Blob) => b.size);",
    // The element's reflected properties, its progress fraction and the error codes' union.
    "import type { FacePolicyErrorCode } from 'facepolicy';",
    'el.ddimSteps = 2; el.cameraYaw = 15; el.arkit = true; el.backend = "wasm";',
    "el.addEventListener('progress', (e) => console.log(e.detail.fraction.toFixed(2), e.detail.loaded));",
    "el.addEventListener('error', (e) => { const code: FacePolicyErrorCode = e.detail.code; console.log(code, e.detail.message); });",
  ].join('\n'));
  writeFileSync(resolve(dir, 'tsconfig.json'), JSON.stringify({
    compilerOptions: { strict: true, noEmit: true, target: 'ES2022', module: 'ESNext', moduleResolution: 'bundler', lib: ['ES2023', 'DOM'], types: [] },
    files: ['index.ts'],
  }));
  try {
    execFileSync('npx', ['tsc', '-p', dir], { cwd: root, stdio: 'pipe' });
  } catch (e) {
    throw new Error(`the declarations do not type-check for a consumer:\n${(e as { stdout: Buffer }).stdout}`);
  }

  // The runtime files the page fetches by URL sit where the default assets URL points.
  for (const f of ['ort/ort-wasm-simd-threaded.wasm', 'ort/ort-wasm-simd-threaded.mjs', 'basis/basis_transcoder.wasm']) {
    expect(existsSync(resolve(root, 'dist-lib', f)), f).toBe(true);
  }
});
