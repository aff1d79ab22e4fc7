import { describe, expect, it } from 'vitest';
import { gaussianNoise } from '../../src/core/policy';

// The worker's noise source: each policy step starts its DDIM run from these values, so they
// must be standard normal (the model was trained on N(0, 1) noise), reproducible per seed, and
// written into the caller's buffer.

/** Standard normal CDF (Abramowitz and Stegun 7.1.26 for erf, |error| < 1.5e-7). */
function phi(x: number): number {
  const z = Math.abs(x) / Math.SQRT2, t = 1 / (1 + 0.3275911 * z);
  const erf = 1 - t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))) * Math.exp(-z * z);
  return x >= 0 ? 0.5 * (1 + erf) : 0.5 * (1 - erf);
}

describe('gaussianNoise', () => {
  const n = 1 << 20;
  const x = gaussianNoise(7)(0, n);

  it('has the moments of a standard normal', () => {
    let m1 = 0, m2 = 0, m3 = 0, m4 = 0;
    for (const v of x) { m1 += v; m2 += v * v; m3 += v * v * v; m4 += v * v * v * v; }
    m1 /= n; m2 /= n; m3 /= n; m4 /= n;
    // Standard errors at n = 2^20: mean 0.001, variance 0.0014, skewness 0.0024, kurtosis 0.0048.
    expect(Math.abs(m1)).toBeLessThan(0.005);
    expect(Math.abs(m2 - 1)).toBeLessThan(0.007);
    expect(Math.abs(m3)).toBeLessThan(0.012);
    expect(Math.abs(m4 - 3)).toBeLessThan(0.05);
  });

  it('follows the normal distribution, tails included (Kolmogorov-Smirnov, tail counts)', () => {
    const s = Float64Array.from(x).sort();
    let d = 0;
    for (let i = 0; i < n; i++) d = Math.max(d, Math.abs((i + 0.5) / n - phi(s[i])));
    expect(d).toBeLessThan(1.63 / Math.sqrt(n)); // the 1 % critical value (the seed is fixed)
    // Beyond the ziggurat's last strip (3.44) the tail method takes over: P(|z| > 3.5) = 4.65e-4,
    // P(|z| > 4.5) = 6.8e-6. A missing or doubled tail is off by far more than these bounds.
    const beyond = (t: number) => x.reduce((c, v) => c + (Math.abs(v) > t ? 1 : 0), 0) / n;
    expect(beyond(3.5)).toBeGreaterThan(3.7e-4);
    expect(beyond(3.5)).toBeLessThan(5.6e-4);
    expect(beyond(4.5)).toBeGreaterThan(0);
    expect(beyond(4.5)).toBeLessThan(2.5e-5);
    expect(x.every(Number.isFinite)).toBe(true);
  });

  it('has no correlation between neighbouring values', () => {
    let c1 = 0, c2 = 0;
    for (let i = 0; i + 2 < n; i++) { c1 += x[i] * x[i + 1]; c2 += x[i] * x[i] * x[i + 1] * x[i + 1]; }
    expect(Math.abs(c1 / n)).toBeLessThan(0.005);
    expect(Math.abs(c2 / n - 1)).toBeLessThan(0.02); // E[x^2 y^2] = 1 when independent
  });

  it('is reproducible per seed, differs between seeds, and fills the buffer it is given', () => {
    const a = gaussianNoise(3), b = gaussianNoise(3), c = gaussianNoise(4);
    const out = new Float32Array(1000);
    const filled = a(0, 1000, out);
    expect(filled).toBe(out);
    expect(Array.from(b(0, 1000))).toEqual(Array.from(out));
    expect(Array.from(c(0, 1000))).not.toEqual(Array.from(out));
    // Successive steps continue the sequence rather than repeating it.
    expect(Array.from(a(1, 1000))).not.toEqual(Array.from(out));
    // A buffer of the wrong length is not written: a new array comes back.
    const small = new Float32Array(10);
    const got = a(2, 20, small);
    expect(got).not.toBe(small);
    expect(got.length).toBe(20);
    expect(small.every((v) => v === 0)).toBe(true);
  });
});
