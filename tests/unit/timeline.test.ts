import { describe, expect, it } from 'vitest';
import { FrameTimeline } from '../../src/face/timeline';

const frame = (v: number) => Float32Array.from([v, 2 * v]);

describe('FrameTimeline', () => {
  it('interpolates model frames to any display time on the clock', () => {
    const tl = new FrameTimeline(30, 2, 10, frame(0));
    tl.push(1, Float32Array.from([1, 2, 2, 4, 3, 6]));
    expect([...tl.sample(10)]).toEqual([0, 0]);
    expect(tl.sample(10 + 0.5 / 30)[0]).toBeCloseTo(0.5, 6);
    expect(tl.sample(10 + 2.25 / 30)[1]).toBeCloseTo(4.5, 5);
    // a 60 Hz display between two 30 fps frames
    expect(tl.sample(10 + 1 / 60 + 2 / 30)[0]).toBeCloseTo(2.5, 5);
  });

  it('holds the last frame when the model is behind, and reports the lead', () => {
    const tl = new FrameTimeline(25, 2, 0, frame(0));
    tl.push(1, frame(7));
    expect(tl.lead(0)).toBeCloseTo(1 / 25, 9);
    expect(tl.lead(1)).toBeLessThan(0);
    expect([...tl.sample(1)]).toEqual([7, 14]);
  });

  it('holds frame 0 before the start time', () => {
    const tl = new FrameTimeline(30, 2, 5, frame(3));
    tl.push(1, frame(9));
    expect([...tl.sample(0)]).toEqual([3, 6]);
  });

  it('drops frames already shown (flat memory on long streams)', () => {
    const tl = new FrameTimeline(30, 2, 0, frame(0));
    for (let n = 1; n <= 3000; n++) tl.push(n, frame(n));
    tl.sample(2999 / 30);
    expect((tl as unknown as { frames: Map<number, unknown> }).frames.size).toBeLessThanOrEqual(3);
    expect(tl.sample(2999.5 / 30)[0]).toBeCloseTo(2999.5, 2);
  });
});
