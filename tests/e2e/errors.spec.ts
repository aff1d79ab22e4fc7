import { expect, test } from '@playwright/test';
import { writeFileSync } from 'node:fs';
import { dropFile, fixture, hook, manifestJson, waitReady } from './helpers';

test.describe('bad audio files show the right message', () => {
  const cases: [string, string, RegExp][] = [
    ['bad_truncated.wav', 'audio-truncated', /bad_truncated\.wav is truncated: its header promises 0\.50 s of audio but the file holds only 0\.02 s/],
    ['bad_no_fmt.wav', 'audio-corrupt', /bad_no_fmt\.wav is not a valid WAV file: it has no format chunk/],
    ['bad_adpcm.wav', 'audio-unsupported', /bad_adpcm\.wav is a WAV file with Microsoft ADPCM-compressed audio/],
    ['bad_text.mp3', 'audio-unsupported', /bad_text\.mp3 is not an audio file this browser can read/],
    ['bad_mp3_cut.mp3', 'audio-corrupt', /bad_mp3_cut\.mp3 looks like MP3 audio, but this browser could not decode it/],
    ['bad_empty.wav', 'audio-empty', /bad_empty\.wav is empty/],
  ];
  test('every broken file, one page', async ({ page }) => {
    await page.goto('/');
    await waitReady(page);
    for (const [name, code, text] of cases) {
      await dropFile(page, fixture(name));
      const message = page.locator('#message');
      await expect(message, name).toHaveAttribute('data-code', code);
      await expect(message, name).toHaveText(text);
      expect((await hook(page)).state).toBe('idle');
    }
  });
});

test('a missing model folder says what is missing', async ({ page }) => {
  await page.goto('/?model=nonexistent');
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'model-load-failed');
  await expect(page.locator('#message')).toContainText('/models/nonexistent/manifest.json: HTTP 404');
  await expect(page.locator('#load-label')).toHaveText('The model could not be loaded.');
});

test('a model file that fails its hash check is refused', async ({ page }) => {
  const manifest = manifestJson();
  const file = manifest.graphs.denoiser.file;
  await page.route(`**/models/default/${file}`, async (route) => {
    const res = await route.fetch();
    const body = Buffer.from(await res.body());
    body[body.length - 1] ^= 0xff; // one flipped byte
    await route.fulfill({ response: res, body });
  });
  await page.goto('/');
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'hash-mismatch');
  await expect(page.locator('#message')).toContainText(`${file} failed its integrity check`);
  expect((await hook(page)).ready).toBe(false);
});

test('an inconsistent manifest is refused before loading graphs', async ({ page }) => {
  await page.route('**/models/default/manifest.json', async (route) => {
    const res = await route.fetch();
    const m = await res.json();
    m.windows.n_act = 12;
    await route.fulfill({ response: res, json: m });
  });
  await page.goto('/');
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'manifest-invalid');
  await expect(page.locator('#message')).toContainText('do not fit horizon');
});

test('no microphone device', async ({ page, context }) => {
  // No fake device flags in this launch: the machine has no capture device at all.
  await context.grantPermissions(['microphone']);
  await page.goto('/');
  await waitReady(page);
  await page.locator('#mic').click();
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'mic-missing');
  await expect(page.locator('#message')).toContainText('No microphone was found');
  expect((await hook(page)).state).toBe('idle');
});

test('a manifest whose files escape the model folder is refused in the page, nothing outside fetched', async ({ page }) => {
  const escaped: string[] = [];
  page.on('request', (r) => { if (!r.url().includes('/models/default/')) escaped.push(r.url()); });
  await page.route('**/models/default/manifest.json', async (route) => {
    const res = await route.fetch();
    const m = await res.json();
    m.graphs.denoiser.file = '%2e%2e/%2e%2e/package.json';
    m.template.file = 'https://evil.example/template.glb';
    await route.fulfill({ response: res, json: m });
  });
  await page.goto('/');
  const message = page.locator('#message');
  await expect(message).toHaveAttribute('data-code', 'manifest-invalid');
  await expect(message).toContainText('graphs.denoiser.file is "%2e%2e/%2e%2e/package.json", which climbs out of the model folder (..)');
  await expect(message).toContainText('template.file is "https://evil.example/template.glb", which is a URL with a scheme (https:)');
  expect((await hook(page)).ready).toBe(false);
  expect(escaped.filter((u) => /package\.json|evil\.example/.test(u))).toEqual([]);
});

/** A float 32-bit WAV made here (no committed blobs): `channels` × `frames` samples from `sample`. */
function floatWav(path: string, channels: number, frames: number, sample: (i: number, c: number) => number): string {
  const data = frames * channels * 4;
  const b = Buffer.alloc(44 + data);
  b.write('RIFF', 0); b.writeUInt32LE(36 + data, 4); b.write('WAVE', 8);
  b.write('fmt ', 12); b.writeUInt32LE(16, 16); b.writeUInt16LE(3, 20); b.writeUInt16LE(channels, 22);
  b.writeUInt32LE(16000, 24); b.writeUInt32LE(16000 * channels * 4, 28); b.writeUInt16LE(channels * 4, 32); b.writeUInt16LE(32, 34);
  b.write('data', 36); b.writeUInt32LE(data, 40);
  for (let i = 0, p = 44; i < frames; i++) for (let c = 0; c < channels; c++, p += 4) b.writeFloatLE(sample(i, c), p);
  writeFileSync(path, b);
  return path;
}

test('odd WAVs made in the test get a specific error in the page, not silent garbage', async ({ page }) => {
  const tone = (i: number) => 0.3 * Math.sin(i / 10);
  const cases: [string, string, RegExp][] = [
    [floatWav(test.info().outputPath('nan.wav'), 1, 16000, (i) => (i === 4000 ? NaN : tone(i))), 'audio-corrupt', /^nan\.wav holds NaN samples \(the first in channel 1 at sample 4000\).*Re-export it/],
    [floatWav(test.info().outputPath('loud.wav'), 1, 16000, (i) => 1000 * tone(i)), 'audio-corrupt', /^loud\.wav has samples far beyond full scale \(±1\): they reach 300\.0 .*Normalise it/],
    [floatWav(test.info().outputPath('many.wav'), 40, 1600, tone), 'audio-unsupported', /^many\.wav has 40 channels; at most 32 can be played .*Mix it down to mono or stereo/],
  ];
  const pageErrors: string[] = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  await page.goto('/');
  await waitReady(page);
  for (const [path, code, text] of cases) {
    await dropFile(page, path);
    const message = page.locator('#message');
    await expect(message, path).toHaveAttribute('data-code', code);
    await expect(message, path).toHaveText(text);
    expect((await hook(page)).state).toBe('idle');
  }
  expect(pageErrors).toEqual([]);
});
