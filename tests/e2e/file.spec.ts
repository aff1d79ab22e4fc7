import { expect, test } from '@playwright/test';
import { dropFile, envelopeAt, fixture, hook, pearson, readPcm16, waitReady } from './helpers';

test('a dropped WAV plays and moves the mouth in sync with the speech', async ({ page }) => {
  // One second of silence, then an espeak-ng sentence (about 5 s).
  const path = fixture('silence_then_speech.wav');
  const audio = readPcm16(path);
  await page.goto('/');
  await waitReady(page);
  await dropFile(page, path);
  await expect(page.locator('#source')).toContainText('silence_then_speech.wav · WAV PCM 16-bit, 1 ch, 22050 Hz');
  // A screenshot while the voice is loud: the mouth should be visibly open.
  await page.waitForFunction(() => {
    const h = (window as any).__facepolicy;
    const last = h.trace[h.trace.length - 1];
    return h.state === 'playing' && last && last.t > 1.6 && h.mouthOpening > 0.6 * Math.max(...h.trace.map((p: any) => p.opening));
  }, null, { timeout: 60_000 });
  const shot = await page.locator('#face').screenshot({ path: test.info().outputPath('talking.png') });
  await test.info().attach('talking', { body: shot, contentType: 'image/png' });
  await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 90_000 });

  const h = await hook(page);
  expect(h.error).toBeNull();
  const seconds = audio.samples.length / audio.rate;
  expect(h.framesReceived).toBeGreaterThanOrEqual(Math.ceil(seconds * h.fps));
  const trace = h.trace.filter((p) => p.t > 0 && p.t < seconds);
  expect(trace.length).toBeGreaterThan(20);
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
    // 0.5 s of a 220 Hz tone at amplitude 0.5 (lossy: loose bounds)
    expect(h.decoded!.seconds).toBeGreaterThan(0.45);
    expect(h.decoded!.seconds).toBeLessThan(0.7);
    expect(h.decoded!.peak).toBeGreaterThan(0.4);
    expect(h.decoded!.peak).toBeLessThan(0.65);
    await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 60_000 });
  }
});
