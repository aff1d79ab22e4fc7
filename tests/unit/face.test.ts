import { describe, expect, it } from 'vitest';
import { MouthMeter } from '../../src/face/mouth';
import { SeamAwareNormals } from '../../src/face/normals';
import { micError } from '../../src/audio/microphone';

/** A UV sphere whose seam column is duplicated, as glTF exporters split vertices along UV seams. */
function seamSphere(rings = 12, segments = 16) {
  const pos: number[] = [];
  for (let r = 0; r <= rings; r++) {
    const th = (Math.PI * r) / rings;
    for (let s = 0; s <= segments; s++) { // s = segments duplicates s = 0
      const ph = (2 * Math.PI * (s % segments)) / segments;
      pos.push(Math.sin(th) * Math.cos(ph), Math.cos(th), Math.sin(th) * Math.sin(ph));
    }
  }
  const idx: number[] = [];
  const w = segments + 1;
  for (let r = 0; r < rings; r++) for (let s = 0; s < segments; s++) {
    const a = r * w + s, b = a + w;
    idx.push(a, a + 1, b, a + 1, b + 1, b);
  }
  return { pos: Float32Array.from(pos), idx };
}

describe('SeamAwareNormals', () => {
  it('gives both copies of a seam vertex the same, outward normal', () => {
    const { pos, idx } = seamSphere();
    const n = new Float32Array(pos.length);
    new SeamAwareNormals(pos, idx).compute(pos, n);
    const w = 17;
    for (let r = 1; r < 12; r++) {
      const a = r * w, b = r * w + 16; // same position, different vertex
      for (let k = 0; k < 3; k++) expect(n[a * 3 + k]).toBeCloseTo(n[b * 3 + k], 6);
      // outward: a unit sphere's normal is its position
      const dot = n[a * 3] * pos[a * 3] + n[a * 3 + 1] * pos[a * 3 + 1] + n[a * 3 + 2] * pos[a * 3 + 2];
      expect(dot).toBeGreaterThan(0.98);
    }
  });

  it('follows the deformation (recomputed from the current positions)', () => {
    const { pos, idx } = seamSphere();
    const normals = new SeamAwareNormals(pos, idx);
    const squashed = Float32Array.from(pos, (v, i) => (i % 3 === 1 ? v * 0.2 : v));
    const n = new Float32Array(pos.length);
    normals.compute(squashed, n);
    const v = 3 * 17 + 4; // a vertex on the upper half
    expect(Math.abs(n[v * 3 + 1])).toBeGreaterThan(Math.abs(pos[v * 3 + 1])); // flatter: normals turn to ±y
  });
});

describe('MouthMeter', () => {
  it('measures how far the lower lip moved away from the upper one', () => {
    // 4 lip vertices: two upper (y = 1), two lower (y = 0), plus an unrelated one.
    const rest = Float32Array.from([0, 1, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 5, 5, 5]);
    const m = new MouthMeter(rest, [0, 1, 2, 3]);
    expect(m.opening(rest)).toBe(0);
    const open = rest.slice();
    open[7] = -0.01; open[10] = -0.01; // lower lip 1 cm down
    open[13] = 99; // not a lip vertex
    expect(m.opening(open)).toBeCloseTo(0.01, 6);
  });
});

describe('microphone errors', () => {
  it.each([
    ['NotAllowedError', 'mic-permission', /denied.*Allow the microphone/],
    ['SecurityError', 'mic-permission', /denied/],
    ['NotFoundError', 'mic-missing', /No microphone was found/],
    ['NotReadableError', 'mic-failed', /another application/],
  ])('%s -> %s', (name, code, message) => {
    const e = micError(new DOMException('x', name));
    expect(e.code).toBe(code);
    expect(e.message).toMatch(message);
  });
});
