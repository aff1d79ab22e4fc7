import { describe, expect, it } from 'vitest';
import { webmLastBlockSeconds, withWebMDuration } from '../../src/export/webm-duration';

const bytes = (...parts: (number[] | string)[]) => Uint8Array.from(parts.flatMap((p) => (typeof p === 'string' ? [...p].map((c) => c.charCodeAt(0)) : p)));

/** The start of a WebM as Chromium's MediaRecorder writes it: a live Segment (unknown size) without Duration. */
function liveWebM() {
  const ebml = bytes([0x1a, 0x45, 0xdf, 0xa3, 0x84], [0x42, 0x82, 0x81, 0x77]); // DocType-ish payload, 4 bytes
  const segment = bytes([0x18, 0x53, 0x80, 0x67, 0x01, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff]);
  const info = bytes([0x15, 0x49, 0xa9, 0x66, 0x90], [0x2a, 0xd7, 0xb1, 0x83, 0x0f, 0x42, 0x40], [0x4d, 0x80, 0x86], 'Chrome');
  const tracks = bytes([0x16, 0x54, 0xae, 0x6b, 0x82, 0xae, 0x80]);
  // Two live Clusters (unknown size): at 5 ms a block of track 1 at +100 ms; at 1000 ms one of track 2 at −100 ms.
  const cluster = bytes([0x1f, 0x43, 0xb6, 0x75, 0x01, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xe7, 0x81, 0x05, 0xa3, 0x85, 0x81, 0x00, 0x64, 0x80, 0x00],
    [0x1f, 0x43, 0xb6, 0x75, 0x01, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xe7, 0x82, 0x03, 0xe8, 0xa3, 0x85, 0x82, 0xff, 0x9c, 0x80, 0x00]);
  return { data: Uint8Array.from([...ebml, ...segment, ...info, ...tracks, ...cluster]), infoAt: ebml.length + segment.length, tail: [...tracks, ...cluster] };
}

describe('WebM duration', () => {
  it('writes a Duration into the Info of a live WebM, in TimecodeScale units, and moves nothing else', () => {
    const { data, infoAt, tail } = liveWebM();
    const out = withWebMDuration(data, 5.74);
    expect(out.length).toBe(data.length + 11);
    expect([...out.subarray(0, infoAt + 4)]).toEqual([...data.subarray(0, infoAt + 4)]);
    expect(out[infoAt + 4]).toBe(0x80 | (16 + 11)); // Info grew by the Duration element
    const d = out.subarray(infoAt + 5 + 16, infoAt + 5 + 27);
    expect([...d.subarray(0, 3)]).toEqual([0x44, 0x89, 0x88]);
    expect(new DataView(d.buffer, d.byteOffset + 3, 8).getFloat64(0, false)).toBeCloseTo(5740, 6); // ms at the 1e6 ns scale
    expect([...out.subarray(out.length - tail.length)]).toEqual(tail);
  });

  it('finds where the last block starts, across live Clusters', () => {
    expect(webmLastBlockSeconds(liveWebM().data)).toBeCloseTo(0.9, 9);
    expect(webmLastBlockSeconds(bytes('RIFF', [0, 0, 0, 0], 'WAVE'))).toBeNull();
  });

  it('leaves files alone that already have a Duration or are not WebM', () => {
    const once = withWebMDuration(liveWebM().data, 2);
    expect(withWebMDuration(once, 3)).toBe(once);
    const riff = bytes('RIFF', [0, 0, 0, 0], 'WAVE');
    expect(withWebMDuration(riff, 1)).toBe(riff);
  });
});
