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
  expect(h.framesReceived).toBeGreaterThanOrEqual(Math.ceil(seconds * h.fps));
  const trace = h.trace.filter((p) => p.t > 0 && p.t < seconds);
  expect(trace.length).toBeGreaterThan(2 * seconds); // sampled at 30 Hz, if the machine keeps up
  const silent = trace.filter((p) => p.t < 0.8).map((p) => Math.abs(p.opening));
  const speaking = trace.filter((p) => p.t > 1.2).map((p) => p.opening);
  const maxSpeaking = Math.max(...speaking);
  expect(maxSpeaking).toBeGreaterThan(1e-3); // the jaw opens by a millimetre or more
  expect(Math.max(...silent)).toBeLessThan(0.25 * maxSpeaking); // and stays still in the silence
  // In sync: mouth opening follows loudness best at (nearly) zero lag.
  const corrAt = (lag: number) => pearson(trace.map((p) => p.opening), trace.map((p) => envelopeAt(audio, p.t - lag)));
  const lags = [-0.3, -0.2, -0.1, -0.05, 0, 0.05, 0.1, 0.2, 0.3];
  const corr = lags.map(corrAt);
  test.info().annotations.push({ type: 'sync', description: lags.map((l, i) => `${l}s:${corr[i].toFixed(2)}`).join(' ') });
  const best = lags[corr.indexOf(Math.max(...corr))];
  expect(corrAt(0)).toBeGreaterThan(0.3);
  expect(Math.abs(best)).toBeLessThanOrEqual(0.1);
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
  // The model has seen what playback needs plus a bounded lead, not the whole file.
  expect(h.audioSent).toBeLessThan(h.playbackTime + 8);
  expect(h.framesReceived / h.fps).toBeLessThan(h.playbackTime + 8);
  expect(h.framesReceived / h.fps).toBeGreaterThan(h.playbackTime);
  await page.locator('#stop').click();
  await expect.poll(async () => (await hook(page)).state).toBe('idle');
});
