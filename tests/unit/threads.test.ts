import { describe, expect, it } from 'vitest';
import { chooseWasmThreads, MAX_WASM_THREADS } from '../../src/core/threads';

// The worker's thread count and the reason the badge and the benchmark show for it.
describe('chooseWasmThreads', () => {
  it('uses one thread without cross-origin isolation, and says why', () => {
    const c = chooseWasmThreads({ requested: 4, cores: 16, crossOriginIsolated: false });
    expect(c.threads).toBe(1);
    expect(c.reason).toMatch(/not cross-origin isolated/);
    expect(c.reason).toMatch(/COOP and COEP/);
    expect(c.reason).toMatch(/4 were asked for/);
  });

  it('leaves one core to the page when it chooses, up to the maximum', () => {
    expect(chooseWasmThreads({ requested: 0, cores: 2, crossOriginIsolated: true }).threads).toBe(1);
    expect(chooseWasmThreads({ requested: 0, cores: 1, crossOriginIsolated: true }).threads).toBe(1);
    expect(chooseWasmThreads({ requested: 0, cores: 0, crossOriginIsolated: true }).threads).toBe(1);
    expect(chooseWasmThreads({ requested: 0, cores: 4, crossOriginIsolated: true }).threads).toBe(3);
    const many = chooseWasmThreads({ requested: 0, cores: 16, crossOriginIsolated: true });
    expect(many.threads).toBe(MAX_WASM_THREADS);
    expect(many.reason).toMatch(/chosen: one per core of 16/);
  });

  it('gives what was asked when the cores allow it', () => {
    const c = chooseWasmThreads({ requested: 2, cores: 8, crossOriginIsolated: true });
    expect(c).toEqual({ threads: 2, reason: '2 threads, as asked' });
    expect(chooseWasmThreads({ requested: 1, cores: 2, crossOriginIsolated: true }).threads).toBe(1);
  });

  it('caps a request at the spare cores: two threads on two cores are never used', () => {
    const c = chooseWasmThreads({ requested: 2, cores: 2, crossOriginIsolated: true });
    expect(c.threads).toBe(1);
    expect(c.reason).toMatch(/^1 thread: 2 were asked for, but this machine has 2 cores and one is left to the page/);
    const big = chooseWasmThreads({ requested: 12, cores: 32, crossOriginIsolated: true });
    expect(big.threads).toBe(MAX_WASM_THREADS);
    expect(big.reason).toMatch(/12 were asked for, but more than 4 threads/);
  });
});
