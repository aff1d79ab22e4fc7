import { describe, expect, it } from 'vitest';
import { validateManifest } from '../../src/core/manifest';
import { AudioStream, PolicyStream, type PolicyGraphs } from '../../src/core/policy';
import { StreamWindows } from '../../src/core/windows';
import { shippedManifest, withoutGuidance } from './golden';
import { runPython } from './python';

// The shipped model's windows and scheduler, run unguided: the stand-in graphs have no closure detector.
const manifest = validateManifest(withoutGuidance(shippedManifest()), 'manifest.json');
const V3 = manifest.vertex_count * 3;
const zeroGraphs: PolicyGraphs = {
  encodeAudio: async () => new Float32Array(manifest.windows.horizon * 8),
  observe: async () => new Float32Array(manifest.windows.horizon * 8),
  predictNoise: async (x) => new Float32Array(x.length),
};

describe('cutting audio into policy steps', () => {
  const loop = () => new PolicyStream(manifest, new Float32Array(V3), zeroGraphs, (_k, n) => new Float32Array(n));

  it('uses the reference windowing (window start, samples needed, frame count)', () => {
    const cs = [0, 8, 16, 24, 800, 8000];
    const ref = runPython<{ start: number[]; needed: number[]; frames: number[] }>(`
from facepolicy.model.config import ModelConfig
from facepolicy.contract.windows import audio_window_start, samples_needed, frames_for_samples
cfg = ModelConfig.from_dict(inp['config'])
print(json.dumps({'start': [audio_window_start(cfg, c) for c in inp['cs']], 'needed': [samples_needed(cfg, c) for c in inp['cs']],
                  'frames': [frames_for_samples(cfg, n) for n in inp['ns']]}))`,
      { config: (shippedManifest() as unknown as { config: unknown }).config, cs, ns: [0, 1, 533, 534, 16000, 160000, 9_600_000] });
    const w = new StreamWindows(manifest);
    expect(cs.map((c) => w.audioWindowStart(c))).toEqual(ref.start);
    expect(cs.map((c) => w.samplesNeeded(c))).toEqual(ref.needed);
    expect([0, 1, 533, 534, 16000, 160000, 9_600_000].map((n) => w.frameCount(n))).toEqual(ref.frames);
  });

  it('gives each step the same window whether audio arrives whole or in uneven pieces', async () => {
    const audio = Float32Array.from({ length: 3 * manifest.sample_rate }, (_, i) => Math.sin(i * 0.01) * (1 + (i % 7)));
    const whole = new AudioStream();
    whole.append(audio);
    const streamed = new AudioStream();
    const l = loop();
    let fed = 0, piece = 0;
    const windows: Float32Array[] = [];
    while (l.c < l.windows.frameCount(audio.length) - 1) {
      // Feed irregular chunks (microphone batches, file reads) until this step's audio is there.
      while (streamed.received < Math.min(audio.length, l.windows.samplesNeeded(l.c)) ) {
        const n = [384, 1000, 17, 4096][piece++ % 4];
        streamed.append(audio.subarray(fed, fed + n));
        fed = Math.min(audio.length, fed + n);
      }
      const w = streamed.window(l.windows.audioWindowStart(l.c), l.audioWindow);
      expect([...w]).toEqual([...whole.window(l.windows.audioWindowStart(l.c), l.audioWindow)]);
      windows.push(w);
      await l.step(w);
      streamed.discard(l.windows.audioWindowStart(l.c)); // memory stays bounded
    }
    expect(windows.length).toBe(Math.ceil((l.windows.frameCount(audio.length) - 1) / manifest.windows.n_act));
    // The first window starts before the audio: zeros there, the audio after.
    const first = whole.window(-100, 200);
    expect(first.subarray(0, 100).every((x) => x === 0)).toBe(true);
    expect(first[100]).toBe(audio[0]);
  });

  it('keeps only what future windows need on a long stream', () => {
    const s = new AudioStream();
    const chunk = new Float32Array(16000).fill(0.5);
    for (let k = 0; k < 600; k++) { s.append(chunk); s.discard(s.received - 20000); }
    expect(s.received).toBe(600 * 16000);
    expect((s as unknown as { buffer: Float32Array }).buffer.length).toBeLessThan(1 << 17);
    expect(s.window(s.received - 10, 20).subarray(0, 10).every((x) => x === 0.5)).toBe(true);
  });
});

describe('the starting noise of each DDIM run', () => {
  // With a denoiser that predicts no noise, DDIM returns its starting sample rescaled, so the
  // frames show exactly which noise went in.
  const z = (k: number, n: number) => Float32Array.from({ length: n }, (_, i) => 1e-3 * Math.sin(1 + i * 0.37 + k));
  const window = new Float32Array(manifest.windows.audio_window);

  it('is scaled by the manifest\'s initial_noise_scale', async () => {
    const scale = manifest.scheduler.initial_noise_scale ?? 1;
    const fromManifest = new PolicyStream(manifest, new Float32Array(V3), zeroGraphs, z);
    expect(fromManifest.initialNoiseScale).toBe(scale);
    const byHand = new PolicyStream(manifest, new Float32Array(V3), zeroGraphs, (k, n) => z(k, n).map((v) => v * scale));
    byHand.initialNoiseScale = 1;
    const a = await fromManifest.step(window);
    const b = await byHand.step(window);
    expect(Math.max(...a.map((v) => Math.abs(v)))).toBeGreaterThan(0);
    expect(a).toEqual(b);
  });
});
