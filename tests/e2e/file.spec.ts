import { expect, test } from '@playwright/test';
import { readFileSync } from 'node:fs';
import { dropFile, envelopeAt, fixture, hook, pearson, readPcm16, waitReady } from './helpers';

// Software WebGL on a busy 2-core machine draws a few frames a second; a smaller page helps.
test.use({ viewport: { width: 800, height: 500 } });

test('a dropped WAV plays and moves the mouth in sync with the speech', async ({ page }) => {
  // One second of silence, then an espeak-ng sentence (about 5 s).
  const path = fixture('silence_then_speech.wav');
  const audio = readPcm16(path);
  await page.goto('/');
  await waitReady(page);
  await dropFile(page, path);
  await expect(page.locator('#source')).toContainText('silence_then_speech.wav · WAV PCM 16-bit, 1 ch, 22050 Hz');
  // A screenshot at the loudest moment of the sentence, when the mouth should be open.
  let loudest = 1.2;
  for (let t = 1.2; t < audio.samples.length / audio.rate - 0.2; t += 1 / 30) if (envelopeAt(audio, t) > envelopeAt(audio, loudest)) loudest = t;
  await page.waitForFunction((t) => {
    const tr = (window as any).__facepolicy.trace;
    return tr.length > 0 && tr[tr.length - 1].t >= t;
  }, loudest, { timeout: 60_000 });
  const shot = await page.locator('#face').screenshot({ path: test.info().outputPath('talking.png') });
  await test.info().attach('talking', { body: shot, contentType: 'image/png' });
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 90_000 });

  const h = await hook(page);
  expect(h.error).toBeNull();
  const seconds = audio.samples.length / audio.rate;
  const n = Math.ceil(seconds * h.fps);
  expect(h.framesReceived).toBeGreaterThanOrEqual(n);

  // The model's frames follow the voice: frame k belongs to time k / fps.
  const frames = Array.from({ length: n - 1 }, (_, i) => ({ t: (i + 1) / h.fps, opening: h.frameOpenings[i + 1] }));
  const silent = frames.filter((f) => f.t < 0.8).map((f) => Math.abs(f.opening));
  const speaking = frames.filter((f) => f.t > 1.2).map((f) => f.opening);
  const maxSpeaking = Math.max(...speaking);
  expect(maxSpeaking).toBeGreaterThan(1e-3); // the jaw opens by a millimetre or more
  expect(Math.max(...silent)).toBeLessThan(0.25 * maxSpeaking); // and stays still in the silence
  // In sync: mouth opening follows loudness best at (nearly) zero lag.
  const corrAt = (lag: number) => pearson(frames.map((f) => f.opening), frames.map((f) => envelopeAt(audio, f.t - lag)));
  const lags = [-0.3, -0.2, -0.1, -0.05, 0, 0.05, 0.1, 0.2, 0.3];
  const corr = lags.map(corrAt);
  const best = lags[corr.indexOf(Math.max(...corr))];
  const summary = lags.map((l, i) => `${l}s:${corr[i].toFixed(2)}`).join(' ');
  test.info().annotations.push({ type: 'sync', description: summary });
  console.log(`mouth opening vs loudness, correlation by lag: ${summary}; max opening ${(maxSpeaking * 1000).toFixed(1)} mm, in silence ${(Math.max(...silent) * 1000).toFixed(2)} mm`);
  expect(corrAt(0)).toBeGreaterThan(0.3);
  expect(Math.abs(best)).toBeLessThanOrEqual(0.1);

  // And the screen shows each frame when its sound plays: what was on show at playback time t
  // is the model's frame at t * fps (interpolated).
  const shown = h.trace.filter((p) => p.t > 0.1 && p.t < seconds - 0.1);
  // Sampled at each drawn frame: software GL on a busy machine draws a few a second (the frame
  // rate is the benchmark's to measure); enough samples for a median is what this check needs.
  expect(shown.length).toBeGreaterThanOrEqual(8);
  const frameAt = (t: number) => {
    const x = t * h.fps, i = Math.floor(x), f = x - i;
    return h.frameOpenings[i] * (1 - f) + (h.frameOpenings[i + 1] ?? h.frameOpenings[i]) * f;
  };
  const errors = shown.map((p) => Math.abs(p.opening - frameAt(p.t))).sort((a, b) => a - b);
  expect(errors[Math.floor(errors.length / 2)]).toBeLessThan(0.05 * maxSpeaking);
});

test('the file picker takes other formats the browser decodes', async ({ page }) => {
  await page.goto('/');
  await waitReady(page);
  for (const [name, format] of [['tone.m4a', 'MP4/M4A'], ['tone.ogg', 'Ogg']]) {
    await page.setInputFiles('#file', fixture(name));
    await page.waitForFunction((n) => (window as any).__facepolicy.decoded && document.querySelector('#source')!.textContent!.startsWith(n), name);
    const h = await hook(page);
    expect(h.decoded!.description).toContain(format);
    // Against ffmpeg's decoding of the same file (lossy codecs: priming and level differ a little).
    const ref = JSON.parse(readFileSync(fixture(`${name}.ref.json`), 'utf8')) as { seconds: number; peak: number[] };
    expect(Math.abs(h.decoded!.seconds - ref.seconds)).toBeLessThan(0.06);
    expect(Math.abs(h.decoded!.peak - Math.max(...ref.peak)) / Math.max(...ref.peak)).toBeLessThan(0.05);
    await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 60_000 });
  }
});

test('a ten-minute file streams through the model step by step', async ({ page }) => {
  await page.goto('/');
  await waitReady(page);
  await page.setInputFiles('#file', fixture('long_10min.wav'));
  await page.waitForFunction(() => (window as any).__facepolicy.playbackTime > 8, null, { timeout: 90_000 });
  const h = await hook(page);
  expect(h.decoded!.seconds).toBeGreaterThan(600);
  expect(h.error).toBeNull();
  // The model has seen what playback needs plus a bounded lead (6 s of animation, the model's
  // look-ahead and a step in flight), not the whole file.
  expect(h.audioSent).toBeLessThan(h.playbackTime + 8);
  expect(h.framesReceived / h.fps).toBeLessThan(h.playbackTime + 8);
  expect(h.framesReceived / h.fps).toBeGreaterThan(h.playbackTime);
  await page.locator('#stop').click();
  await expect.poll(async () => (await hook(page)).state).toBe('idle');
});

test('twenty quick drops: the last one plays, every earlier one is stopped and released', async ({ page }) => {
  // Counts the page's AudioContexts that are not closed (file playback makes one per session).
  await page.addInitScript(() => {
    const open = new Set<AudioContext>();
    (window as any).__openContexts = open;
    window.AudioContext = class extends AudioContext {
      constructor(opts?: AudioContextOptions) {
        super(opts);
        open.add(this);
        this.addEventListener('statechange', () => { if (this.state === 'closed') open.delete(this); });
      }
    };
  });
  await page.goto('/');
  await waitReady(page);
  // 19 drops of one file, then another, in one task: no decode finishes before the last drop.
  const files = { long: [...readFileSync(fixture('silence_then_speech.wav'))], last: [...readFileSync(fixture('speech_22k.wav'))] };
  await page.evaluate(({ long, last }) => {
    const drop = (bytes: number[], name: string) => {
      const dataTransfer = new DataTransfer();
      dataTransfer.items.add(new File([new Uint8Array(bytes)], name));
      document.querySelector('#drop')!.dispatchEvent(new DragEvent('drop', { dataTransfer, bubbles: true, cancelable: true }));
    };
    for (let k = 0; k < 19; k++) drop(long, 'silence_then_speech.wav');
    drop(last, 'speech_22k.wav');
  }, files);
  await expect(page.locator('#source')).toContainText('speech_22k.wav ·');
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'playing', null, { timeout: 60_000 });
  await page.waitForTimeout(1000);
  expect(await page.evaluate(() => (window as any).__openContexts.size)).toBe(1);
  const h = await hook(page);
  expect(h.error).toBeNull();
  expect(h.decoded!.seconds).toBeCloseTo(5.74, 2); // speech_22k.wav, not the other file
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 60_000 });
  await page.waitForTimeout(500);
  expect(await page.evaluate(() => (window as any).__openContexts.size)).toBe(0);
});
