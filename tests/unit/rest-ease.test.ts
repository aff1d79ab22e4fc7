import { describe, expect, it } from 'vitest';
import { AudioKeeper } from '../../src/player/audio-keeper';
import { EASE_SECONDS, RestEase } from '../../src/player/rest-ease';

describe('RestEase: the face settling after an interrupt', () => {
  const rest = new Float32Array([0, 0, 0, 1, 1, 1]);
  const open = new Float32Array([0, -0.01, 0, 1, 0.98, 1]);

  it('starts where the face was, moves only towards rest, and is exactly at rest from start + seconds on', () => {
    const ease = new RestEase(open, rest, 10);
    expect(Array.from(ease.sample(10)!)).toEqual(Array.from(open));
    let last = Infinity;
    for (let t = 10; t < 10 + EASE_SECONDS; t += 0.01) {
      const d = Math.abs(ease.sample(t)![1] - rest[1]);
      expect(d).toBeLessThanOrEqual(last);
      last = d;
    }
    expect(ease.sample(10 + EASE_SECONDS)).toBeUndefined(); // over: the caller draws the rest pose itself
    expect(ease.sample(11)).toBeUndefined();
    expect(EASE_SECONDS).toBeLessThan(0.2); // the bar: at rest within 200 ms of an interrupt
  });

  it('keeps its own copy of where it started (the renderer reuses its buffer)', () => {
    const from = open.slice();
    const ease = new RestEase(from, rest, 0);
    from.fill(5);
    expect(ease.sample(0)![1]).toBeCloseTo(-0.01, 6);
  });
});

describe('AudioKeeper: live audio kept for the recording', () => {
  it('keeps copies up to its cap and starts again on reset', () => {
    const keeper = new AudioKeeper(5);
    const a = new Float32Array([1, 2, 3]);
    keeper.add(a);
    a.fill(0); // the batch itself goes on to the worker
    keeper.add(new Float32Array([4, 5, 6]));
    keeper.add(new Float32Array([7]));
    expect(Array.from(keeper.joined())).toEqual([1, 2, 3, 4, 5, 6]);
    keeper.reset();
    keeper.add(new Float32Array([9]));
    expect(Array.from(keeper.joined())).toEqual([9]);
  });
});
