import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { validateManifest } from '../../src/core/manifest';
import { StreamWindows } from '../../src/core/windows';
import { MODEL_DIR } from './golden';

const raw = JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8'));
const manifest = validateManifest(JSON.parse(JSON.stringify(raw)), 'manifest.json');
const w = new StreamWindows(manifest);

// Against the Python reference: chunking.test.ts; step by step through the golden run: golden.test.ts.
describe('the window arithmetic (src/core/windows.ts)', () => {
  it('is the manifest\'s own formulas, written out in its windows block', () => {
    // models/default spells them out: audio_window_start, samples_needed, frame_count.
    expect(raw.windows.audio_window_start).toBe('floor((c - (n_obs - 1)) * sample_rate / fps + 0.5) - audio_left');
    expect(raw.windows.samples_needed).toBe('audio_window_start + audio_window');
    expect(raw.windows.frame_count).toBe('ceil(samples * fps / sample_rate)');
    const { n_obs, audio_left, audio_window } = raw.windows, sr = raw.sample_rate, fps = raw.fps;
    for (const c of [0, 8, 16, 800, 24_000]) {
      const start = Math.floor(((c - (n_obs - 1)) * sr) / fps + 0.5) - audio_left;
      expect(w.audioWindowStart(c)).toBe(start);
      expect(w.samplesNeeded(c)).toBe(start + audio_window);
    }
    for (const n of [1, 533, 534, 16_000, 9_600_000]) expect(w.frameCount(n)).toBe(Math.ceil((n * fps) / sr));
    expect(w.frameCount(0)).toBe(1); // x^0 exists without audio
    expect(w.audioWindow).toBe(w.expectedAudioWindow);
  });

  it('gives the look-ahead of contract v2 and the manifest\'s own value', () => {
    expect(w.lookaheadSamples).toBe(6668);
    expect(w.lookaheadSamples).toBe(manifest.windows.lookahead_samples);
    // What it means: the first step's audio ends that far after its first emitted frame's time.
    expect(w.samplesNeeded(0) - Math.floor(manifest.sample_rate / manifest.fps)).toBe(w.lookaheadSamples);
  });
});
