/**
 * MediaRecorder writes WebM as a live stream: its Segment has no Duration, so players show no
 * length and cannot seek. This writes the Duration element into the Segment's Info (EBML), the
 * one change such files need; nothing else in the file moves except by the bytes inserted.
 */
const EBML_HEADER = 0x1a45dfa3;
const SEGMENT = 0x18538067;
const INFO = 0x1549a966;
const TIMECODE_SCALE = 0x2ad7b1;
const DURATION = 0x4489;
const CLUSTER = 0x1f43b675;
const CLUSTER_TIMECODE = 0xe7;
const SIMPLE_BLOCK = 0xa3;
const BLOCK_GROUP = 0xa0;
const BLOCK = 0xa1;

interface Element { id: number; start: number; dataStart: number; size: number | null }

/** An element ID (its marker bits kept, as IDs are written) and its size at `pos`. */
function readElement(b: Uint8Array, pos: number): Element | null {
  const idLen = vintLength(b[pos]);
  if (idLen === 0 || idLen > 4 || pos + idLen >= b.length) return null;
  let id = 0;
  for (let i = 0; i < idLen; i++) id = id * 256 + b[pos + i];
  const sizePos = pos + idLen;
  const sizeLen = vintLength(b[sizePos]);
  if (sizeLen === 0 || sizePos + sizeLen > b.length) return null;
  let size = b[sizePos] & (0xff >> sizeLen);
  let allOnes = size === 0xff >> sizeLen;
  for (let i = 1; i < sizeLen; i++) { size = size * 256 + b[sizePos + i]; allOnes &&= b[sizePos + i] === 0xff; }
  return { id, start: pos, dataStart: sizePos + sizeLen, size: allOnes ? null : size };
}

function vintLength(first: number): number {
  for (let n = 1; n <= 8; n++) if (first & (0x80 >> (n - 1))) return n;
  return 0;
}

function encodeSize(size: number): Uint8Array {
  for (let n = 1; n <= 8; n++) {
    if (size < 2 ** (7 * n) - 1) {
      const out = new Uint8Array(n);
      let v = size;
      for (let i = n - 1; i >= 0; i--) { out[i] = v % 256; v = Math.floor(v / 256); }
      out[0] |= 0x80 >> (n - 1);
      return out;
    }
  }
  throw new Error(`EBML size ${size} is too large`);
}

/**
 * Where the last block of a WebM starts, in seconds: the recording's real length (give or take
 * the last frame's duration). Live files have Clusters of unknown size, so the Segment is read
 * as a flat run of elements, descending into Clusters and BlockGroups.
 */
export function webmLastBlockSeconds(data: Uint8Array, scale = 1_000_000): number | null {
  const header = readElement(data, 0);
  if (!header || header.id !== EBML_HEADER || header.size === null) return null;
  const segment = readElement(data, header.dataStart + header.size);
  if (!segment || segment.id !== SEGMENT) return null;
  let pos = segment.dataStart;
  let cluster = 0, last: number | null = null;
  while (pos < data.length) {
    const el = readElement(data, pos);
    if (!el) break;
    if (el.id === CLUSTER || el.id === BLOCK_GROUP) { pos = el.dataStart; continue; } // descend
    if (el.size === null || el.dataStart + el.size > data.length) break;
    if (el.id === CLUSTER_TIMECODE) {
      cluster = 0;
      for (let i = 0; i < el.size; i++) cluster = cluster * 256 + data[el.dataStart + i];
    } else if (el.id === SIMPLE_BLOCK || el.id === BLOCK) {
      const trackLen = vintLength(data[el.dataStart]);
      const rel = new DataView(data.buffer, data.byteOffset + el.dataStart + trackLen, 2).getInt16(0, false);
      last = Math.max(last ?? -Infinity, cluster + rel);
    }
    pos = el.dataStart + el.size;
  }
  return last === null ? null : (last * scale) / 1e9;
}

/**
 * The same WebM with a Duration of `seconds`. Returns the input untouched when it is not a WebM
 * this can read, or already has a Duration.
 */
export function withWebMDuration(data: Uint8Array, seconds: number): Uint8Array {
  const header = readElement(data, 0);
  if (!header || header.id !== EBML_HEADER || header.size === null) return data;
  const segment = readElement(data, header.dataStart + header.size);
  // A Segment of known size would need its size rewritten too; live writers leave it unknown.
  if (!segment || segment.id !== SEGMENT || segment.size !== null) return data;
  // Info comes before the first Cluster; walk the Segment's children to it.
  let pos = segment.dataStart;
  let info: Element | null = null;
  for (let guard = 0; guard < 64 && pos < data.length; guard++) {
    const el = readElement(data, pos);
    if (!el || el.size === null) return data;
    if (el.id === INFO) { info = el; break; }
    pos = el.dataStart + el.size;
  }
  if (!info || info.size === null) return data;
  let scale = 1_000_000; // nanoseconds per timecode unit (the default: milliseconds)
  for (let p = info.dataStart; p < info.dataStart + info.size;) {
    const el = readElement(data, p);
    if (!el || el.size === null) return data;
    if (el.id === DURATION) return data;
    if (el.id === TIMECODE_SCALE) { scale = 0; for (let i = 0; i < el.size; i++) scale = scale * 256 + data[el.dataStart + i]; }
    p = el.dataStart + el.size;
  }
  const duration = new Uint8Array(11);
  duration.set([0x44, 0x89, 0x88]);
  new DataView(duration.buffer).setFloat64(3, (seconds * 1e9) / scale, false);
  const infoId = data.subarray(info.start, info.start + 4);
  const infoSize = encodeSize(info.size + duration.length);
  const body = data.subarray(info.dataStart, info.dataStart + info.size);
  const rest = data.subarray(info.dataStart + info.size);
  const out = new Uint8Array(info.start + 4 + infoSize.length + body.length + duration.length + rest.length);
  let o = 0;
  for (const part of [data.subarray(0, info.start), infoId, infoSize, body, duration, rest]) { out.set(part, o); o += part.length; }
  return out;
}
