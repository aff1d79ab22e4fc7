import { resolve } from 'node:path';
import { test, type CDPSession, type Page } from '@playwright/test';
import { chromiumArgs } from '../../playwright.config';
import { dropFile, envelopeAt, hook, manifestJson, pearson, readPcm16, waitReady } from '../e2e/helpers';
import { openFace, startLibraryServer } from '../e2e/live-page';
import { bench, BENCH_FIXTURES, budget, f, instrument, manifest, stats, table, writeSection } from './lib';

// Latency of the microphone path and A/V sync of file playback, with the main thread's long
// tasks and rendered frame rate while each streams. Default settings (K, threads) throughout.

const onsetWav = resolve(BENCH_FIXTURES, 'onsets_48k.wav');
test.use({
  launchOptions: {
    executablePath: '/usr/bin/chromium',
    args: [...chromiumArgs, '--use-fake-device-for-media-stream', '--use-fake-ui-for-media-stream', `--use-file-for-fake-audio-capture=${onsetWav}`],
  },
});

const MIC_SECONDS = 40;
const HIDDEN_SECONDS = 12;
const FILE = resolve(BENCH_FIXTURES, 'speech_x5_48k.wav');

interface MainThread {
  seconds: number; longTasks: number; longestMs: number; longTaskMsPerSecond: number; renderedFps: number; animationFps: number;
  /** Chromium's own accounting of the page's main thread (DevTools Performance metrics), ms per second. */
  busy: { task: number; script: number; layout: number; style: number };
}

type Metrics = Record<string, number>;
const sessions = new WeakMap<Page, CDPSession>();
/** Chromium's cumulative main-thread time counters of a page (seconds), counted from the first call. */
async function metrics(page: Page): Promise<Metrics> {
  let cdp = sessions.get(page);
  if (!cdp) {
    cdp = await page.context().newCDPSession(page);
    await cdp.send('Performance.enable');
    sessions.set(page, cdp);
  }
  const r = await cdp.send('Performance.getMetrics');
  return Object.fromEntries(r.metrics.map((m) => [m.name, m.value]));
}

/** Long tasks, frame rates and busy time between two moments of a page (page clock, ms). */
async function mainThread(page: Page, t0: number, shown0: number, rafs0: number, m0: Metrics): Promise<MainThread> {
  const m1 = await metrics(page);
  const t1 = await page.evaluate(() => performance.now());
  const b = await bench(page);
  const h = await hook(page);
  const tasks = b.longTasks.filter((x) => x.start >= t0 && x.start < t1);
  const seconds = (t1 - t0) / 1000;
  return {
    seconds, longTasks: tasks.length, longestMs: Math.max(0, ...tasks.map((x) => x.duration)),
    longTaskMsPerSecond: tasks.reduce((a, x) => a + x.duration, 0) / seconds,
    renderedFps: (h.framesShown - shown0) / seconds, animationFps: (b.rafs - rafs0) / seconds,
    busy: Object.fromEntries((['task', 'script', 'layout', 'style'] as const).map((k) => {
      const name = { task: 'TaskDuration', script: 'ScriptDuration', layout: 'LayoutDuration', style: 'RecalcStyleDuration' }[k];
      return [k, ((m1[name] - m0[name]) * 1000) / seconds];
    })) as MainThread['busy'],
  };
}

const mainRow = (what: string, m: MainThread) => [what, f(m.seconds, 0), m.longTasks, f(m.longestMs, 0), f(m.longTaskMsPerSecond, 0), `${f(m.busy.task, 0)} (${f(m.busy.script, 0)} / ${f(m.busy.layout + m.busy.style, 0)})`, f(m.renderedFps, 1), f(m.animationFps, 1)];
const mainBudget = (m: MainThread) => [
  budget('no main-thread long task > 50 ms while streaming', `${m.longTasks} long task(s), longest ${f(m.longestMs, 0)} ms`, m.longTasks === 0),
  budget('≥ 55 rendered fps', `${f(m.renderedFps, 1)} fps`, m.renderedFps >= 55),
];
const MAIN_HEAD = ['while', 'seconds', 'long tasks (> 50 ms)', 'longest ms', 'long-task ms per s', 'main thread busy ms per s (script / style + layout)', 'rendered fps', 'animation frames per s'];

/**
 * Onset -> mouth latency: the mouth counts as open once its opening passes 30 % of the way from
 * closed (10th percentile over the session) to open (90th): the first such 30 Hz sample after
 * each speech onset (page clock, ms; the trace's `t` in seconds).
 */
function onsetLatencies(trace: { t: number; opening: number }[], onsets: number[]) {
  const openings = trace.map((p) => p.opening).sort((a, b) => a - b);
  const closed = openings[Math.floor(0.1 * openings.length)], open = openings[Math.floor(0.9 * openings.length)];
  const threshold = closed + 0.3 * (open - closed);
  const latencies: number[] = [];
  let missed = 0, ambiguous = 0;
  for (const onset of onsets.slice(1)) { // the first onset meets a cold start of the stream
    // A mouth still open from the previous sentence at the onset makes it unmeasurable.
    const before = trace.filter((p) => p.t * 1000 <= onset).pop();
    if (!before || before.opening > threshold) { ambiguous++; continue; }
    const hit = trace.find((p) => p.t * 1000 > onset && p.opening > threshold);
    const ms = hit ? hit.t * 1000 - onset : Infinity;
    if (ms < 2000) latencies.push(ms); else missed++;
  }
  return { latencies, missed, ambiguous, threshold };
}

test('microphone latency and main thread', async ({ page }) => {
  test.setTimeout(10 * 60_000);
  await instrument(page);
  await page.goto('/');
  await waitReady(page, 300_000);
  const m0 = await metrics(page);
  const t0 = await page.evaluate(() => performance.now());
  const { framesShown: shown0 } = await hook(page);
  const { rafs: rafs0 } = await bench(page);
  await page.locator('#mic').click();
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'mic', null, { timeout: 60_000 });
  await page.waitForTimeout(MIC_SECONDS * 1000);
  const main = await mainThread(page, t0, shown0, rafs0, m0);
  const h = await hook(page);
  const b = await bench(page);
  // The same, with the face's canvas hidden: it is still rendered every frame, but not presented,
  // which separates the app's own main-thread work from the browser putting the canvas on screen.
  await page.evaluate(() => { (document.getElementById('face') as HTMLElement).style.visibility = 'hidden'; });
  const hidden0 = { m: await metrics(page), t: await page.evaluate(() => performance.now()), shown: (await hook(page)).framesShown, rafs: (await bench(page)).rafs };
  await page.waitForTimeout(HIDDEN_SECONDS * 1000);
  const hidden = await mainThread(page, hidden0.t, hidden0.shown, hidden0.rafs, hidden0.m);
  await page.locator('#mic').click();
  if (h.error) throw new Error(`the microphone session failed: ${JSON.stringify(h.error)}`);

  const firstOnset = b.onsets[0] ?? Infinity;
  const { latencies, missed, ambiguous, threshold } = onsetLatencies(h.trace, b.onsets);
  const lat = stats(latencies);
  if (b.capture.batches === 0) throw new Error('the capture worklet delivered nothing: the microphone did not start');
  if (b.onsets.length < 2) throw new Error(`no speech onsets found in what the capture worklet delivered (${b.capture.batches} batches at ${b.capture.rate} Hz, peak ${b.capture.peak.toFixed(3)}, longest near-silence ${b.capture.longestQuiet.toFixed(2)} s): is the fake microphone playing ${onsetWav}?`);
  const text = [
    `Fake microphone: 2 s of silence, then 1.2 s of espeak-ng speech, looped by Chromium; ${MIC_SECONDS} s, K = ${manifest.scheduler.ddim_steps}, backend ${h.backend?.backend} with ${h.backend?.threads} thread(s).`,
    'Latency = from the speech onset sample entering the page from the capture worklet (page clock: batch arrival minus the samples after it) to the first 30 Hz sample of the face on screen whose mouth opening passes 30 % of its closed-to-open range (± 33 ms sampling).',
    '',
    table(['onsets measured', 'skipped (mouth open at the onset)', 'missed (no opening within 2 s)', 'latency p50 ms', 'p95 ms', 'min ms', 'max ms', 'the app\'s own display delay (s)'],
      [[latencies.length, ambiguous, missed, f(lat.p50, 0), f(lat.p95, 0), f(lat.min, 0), f(lat.max, 0), f(h.micLatency, 3)]]),
    '',
    table(MAIN_HEAD, [mainRow('microphone streaming', main), mainRow('the same, face canvas hidden (rendered, not presented)', hidden)]),
    '',
    budget('microphone latency ≤ 400 ms', `p50 ${f(lat.p50, 0)} ms, p95 ${f(lat.p95, 0)} ms${missed ? `, ${missed} onset(s) without a mouth opening` : ''}`, lat.n > 0 && lat.p95 <= 400 && missed === 0),
    ...mainBudget(main),
  ].join('\n');
  writeSection('4-mic-latency', 'Microphone latency, main thread while streaming the microphone', text, { latencies, missed, ambiguous, threshold, firstOnset, micDelay: h.micLatency, backend: h.backend, mainThread: main, mainThreadCanvasHidden: hidden, onsets: b.onsets.length });
});

test('file playback A/V sync and main thread', async ({ page }) => {
  test.setTimeout(10 * 60_000);
  await instrument(page);
  await page.goto('/');
  await waitReady(page, 300_000);
  const { framesShown: shown0 } = await hook(page);
  const { rafs: rafs0 } = await bench(page);
  const m0 = await metrics(page);
  const t0 = await page.evaluate(() => performance.now());
  await dropFile(page, FILE);
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'playing', null, { timeout: 120_000 });
  await page.waitForFunction(() => (window as any).__facepolicy.playbackTime > 25, null, { timeout: 10 * 60_000 });
  const main = await mainThread(page, t0, shown0, rafs0, m0);
  const h = await hook(page);
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 10 * 60_000 });
  if (h.error) throw new Error(`playback failed: ${JSON.stringify(h.error)}`);

  // The face on screen sampled at 30 Hz with the audio clock (seconds heard) against the mouth
  // opening of every model frame: the frame offset that best explains what was shown is the A/V
  // error of the pipeline (0 = frame n on screen exactly when its audio is heard).
  const fps = manifest.fps;
  const frames = h.frameOpenings;
  const at = (pos: number) => {
    const i = Math.floor(pos), t = pos - i;
    return i < 0 || i + 1 >= frames.length ? NaN : frames[i] + t * (frames[i + 1] - frames[i]);
  };
  const samples = h.trace.filter((p) => p.t > 0.5 && p.t * fps < frames.length - 2);
  const err = (lag: number) => {
    let s = 0, n = 0;
    for (const p of samples) { const v = at(p.t * fps - lag); if (!Number.isNaN(v)) { s += (p.opening - v) ** 2; n++; } }
    return n ? Math.sqrt(s / n) : Infinity;
  };
  let best = 0;
  for (let lag = -5; lag <= 5.0001; lag += 0.05) if (err(lag) < err(best)) best = lag;
  const spread = stats(h.frameOpenings).max - stats(h.frameOpenings).min;
  // The model's own timing, from its frames alone: the lag between the sound's loudness at frame
  // n's time and the mouth of the frames around n (positive: the mouth follows the sound).
  const audio = readPcm16(FILE);
  const n = Math.min(frames.length, Math.floor(audio.samples.length / audio.rate * fps));
  const env = Array.from({ length: n }, (_, i) => envelopeAt(audio, i / fps, fps));
  const corrAt = (lag: number) => {
    const xs: number[] = [], ys: number[] = [];
    for (let i = 0; i < n; i++) if (i + lag >= 0 && i + lag < n) { xs.push(env[i]); ys.push(frames[i + lag]); }
    return pearson(xs, ys);
  };
  let bestLag = 0;
  for (let l = -6; l <= 9; l++) if (corrAt(l) > corrAt(bestLag)) bestLag = l;
  const text = [
    `File playback of ${f(h.decoded?.seconds ?? 0, 1)} s of espeak-ng speech (48 kHz WAV), K = ${manifest.scheduler.ddim_steps}, backend ${h.backend?.backend} with ${h.backend?.threads} thread(s); ${h.stalls} playback stall(s).`,
    'A/V error = the frame offset (0.05-frame steps, ±5 frames) that best maps the 30 Hz samples of the mouth on screen, taken with the audio clock the page reads (AudioContext output timestamp), onto the mouth of each model frame.',
    '',
    table(['samples', 'A/V error (frames)', 'residual RMS (mm)', 'mouth range over the file (mm)', 'model: loudness → mouth lag (frames; correlation)'],
      [[samples.length, f(best, 2), f(err(best) * 1000, 3), f(spread * 1000, 2), `${bestLag} (${f(corrAt(bestLag), 2)})`]]),
    '',
    table(MAIN_HEAD, [mainRow('file playback', main)]),
    '',
    budget('file playback A/V error ≤ 1 frame', `${f(best, 2)} frames`, Math.abs(best) <= 1),
    ...mainBudget(main),
  ].join('\n');
  writeSection('5-av-sync', 'File playback A/V sync, main thread while playing a file', text, { avErrorFrames: best, residualRms: err(best), stalls: h.stalls, loudnessToMouthLagFrames: bestLag, loudnessToMouthCorrelation: corrAt(bestLag), mainThread: main, samples: samples.length });
});

test('WebRTC track latency (attach)', async ({ page }) => {
  test.setTimeout(10 * 60_000);
  // The fake microphone (the onsets file) sent over an RTCPeerConnection to a second one in the
  // same page; the face attaches the received track, as a call page does with its remote audio.
  const { server, url } = await startLibraryServer();
  try {
    await instrument(page);
    await openFace(page, url);
    const lip: number[] = manifestJson().regions.lip;
    const r = await page.evaluate(async ({ lip, seconds }) => {
      const face = (window as any).face;
      const rest: Float32Array = face.template.restPositions;
      // The capture file as it is: no echo cancellation, noise suppression or gain control on it.
      const mic = await navigator.mediaDevices.getUserMedia({ audio: { echoCancellation: false, noiseSuppression: false, autoGainControl: false } });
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
      const connected = new Promise<void>((ok) => { const t = setInterval(() => { if (b.connectionState === 'connected') { clearInterval(t); ok(); } }, 20); });
      await Promise.race([connected, new Promise((_, fail) => setTimeout(() => fail(new Error(`the peer connection did not connect (${b.connectionState})`)), 30_000))]);
      // As a call page does: the remote audio plays through an <audio> element (muted: a bench makes no sound).
      const audio = document.createElement('audio');
      audio.muted = true;
      audio.srcObject = new MediaStream([track]);
      await audio.play().catch(() => {});
      await face.attach(track);
      // The face on screen at 30 Hz on its clock: the lips' mean distance from rest as the opening.
      const trace: { t: number; opening: number }[] = [];
      const timer = setInterval(() => {
        const now = face.now();
        if (!now) return;
        let s = 0;
        for (const i of lip) s += Math.hypot(now.vertices[3 * i] - rest[3 * i], now.vertices[3 * i + 1] - rest[3 * i + 1], now.vertices[3 * i + 2] - rest[3 * i + 2]);
        trace.push({ t: now.time, opening: s / lip.length });
      }, 1000 / 30);
      await new Promise((ok) => setTimeout(ok, seconds * 1000));
      clearInterval(timer);
      const delay = face.inputDelay;
      face.stop();
      a.close(); b.close(); mic.getTracks().forEach((t) => t.stop());
      return { trace, delay, backend: face.backend, errors: (window as any).live.errors as string[] };
    }, { lip, seconds: MIC_SECONDS });
    const b = await bench(page);
    if (r.errors.length) throw new Error(`the attached track failed: ${r.errors.join('; ')}`);
    if (b.onsets.length < 2) throw new Error(`no speech onsets in what the face captured from the track (${b.capture.batches} batches at ${b.capture.rate} Hz, peak ${b.capture.peak.toFixed(3)})`);
    const { latencies, missed, ambiguous } = onsetLatencies(r.trace, b.onsets);
    const lat = stats(latencies);
    const text = [
      `The fake microphone (2 s of silence, then 1.2 s of espeak-ng speech, looped) sent through an RTCPeerConnection pair in the page; the face attaches the received track. ${MIC_SECONDS} s, K = ${manifest.scheduler.ddim_steps}, backend ${r.backend?.backend} with ${r.backend?.threads} thread(s).`,
      'Latency = from the speech onset sample entering the page from the face\'s capture worklet (the received track; page clock) to the first 30 Hz sample of the face whose lips\' mean distance from rest passes 30 % of its closed-to-open range.',
      '',
      table(['onsets measured', 'skipped (mouth open at the onset)', 'missed (no opening within 2 s)', 'latency p50 ms', 'p95 ms', 'min ms', 'max ms', 'reported inputDelay (s)'],
        [[latencies.length, ambiguous, missed, f(lat.p50, 0), f(lat.p95, 0), f(lat.min, 0), f(lat.max, 0), f(r.delay, 3)]]),
      '',
      // The onsets repeat every 3.2 s: a face further behind than that matches a later onset.
      budget('WebRTC track latency within the microphone\'s budget (≤ 400 ms)', `p50 ${f(lat.p50, 0)} ms, p95 ${f(lat.p95, 0)} ms, reported delay ${f(r.delay, 2)} s${r.delay > 3 ? ' (beyond the 3.2 s loop: the onset match is aliased)' : ''}${missed ? `, ${missed} onset(s) without a mouth opening` : ''}`, lat.n > 0 && lat.p95 <= 400 && missed === 0 && r.delay < 3),
    ].join('\n');
    writeSection('4b-webrtc-latency', 'WebRTC track latency (attach)', text, { latencies, missed, ambiguous, inputDelay: r.delay, backend: r.backend, onsets: b.onsets.length });
  } finally {
    server.close();
  }
});
