import { FacePolicyError } from '../core/errors';
import { GRAPH_NAMES, templateSha256, validateManifest, type GraphName, type Manifest } from '../core/manifest';
import { checkModelFolder, resolveModelFile } from './model-paths';

export interface LoadedModel {
  baseUrl: string;
  manifest: Manifest;
  graphs: Record<GraphName, ArrayBuffer>;
  template: ArrayBuffer;
}

export interface LoadProgress {
  loaded: number;
  total: number;
  file: string;
}

/** Download limits of a model folder's files (every one can be lowered for tests). */
export interface DownloadLimits {
  /** Largest graph file, bytes (default 200 MB): checked from Content-Length before a byte is read, and while reading. */
  maxGraphBytes: number;
  /** Largest template, manifest or golden file, bytes (default 64 MB). */
  maxFileBytes: number;
  /** No bytes for this long (also before the response's headers): the download has stalled (default 20 s). */
  stallMs: number;
  /** The most one file's download may take, all of it (default 10 min). */
  timeoutMs: number;
  /** Retries of a download that stalled, timed out, was cut or got a 5xx (default 2). */
  retries: number;
  /** Wait before the first retry; doubled for each next one (default 500 ms). */
  retryDelayMs: number;
}

export const DEFAULT_LIMITS: DownloadLimits = {
  maxGraphBytes: 200e6, maxFileBytes: 64e6, stallMs: 20_000, timeoutMs: 600_000, retries: 2, retryDelayMs: 500,
};

export interface LoadOptions {
  /** Load a model folder from another origin than the page's (default false: same origin only). */
  allowCrossOrigin?: boolean;
  limits?: Partial<DownloadLimits>;
}

/**
 * Fetches a model folder: the manifest, then every graph and the template, each checked against
 * the manifest's sha256 before anything uses it. Every download is capped in size (before it is
 * buffered), watched for stalls and timed out, and retried when the network failed it; the
 * first file that fails stops the others. The hash is SubtleCrypto's over the capped buffer.
 */
export async function loadModel(
  baseUrl: string,
  onProgress: (p: LoadProgress) => void = () => {},
  fetchFn: typeof fetch = fetch,
  opts: LoadOptions = {},
): Promise<LoadedModel> {
  const limits = { ...DEFAULT_LIMITS, ...opts.limits };
  const base = baseUrl.endsWith('/') ? baseUrl : `${baseUrl}/`;
  checkModelFolder(base, globalThis.location?.href, opts.allowCrossOrigin ?? false);
  const manifestUrl = `${base}manifest.json`;
  const text = new TextDecoder().decode(await fetchBinary(manifestUrl, fetchFn, () => {}, { ...limits, maxBytes: limits.maxFileBytes, exactLength: false }));
  let raw: unknown;
  try {
    raw = JSON.parse(text);
  } catch (e) {
    throw new FacePolicyError('manifest-invalid', `${manifestUrl} is not valid JSON: ${(e as Error).message}`);
  }
  const manifest = validateManifest(raw, manifestUrl);
  const fields = [...GRAPH_NAMES.map((g) => `graphs.${g}.file`), 'template.file'];
  const files = [...GRAPH_NAMES.map((g) => manifest.graphs[g].file), manifest.template.file];
  const hashes = [...GRAPH_NAMES.map((g) => manifest.files[manifest.graphs[g].file]), templateSha256(manifest)];
  const caps = [...GRAPH_NAMES.map(() => limits.maxGraphBytes), limits.maxFileBytes];
  // Resolved (and refused) before any file is fetched.
  const urls = files.map((file, i) => resolveModelFile(base, fields[i], file, manifestUrl));
  // Sizes are known only from Content-Length; until every response has arrived, the bar grows.
  const sizes = new Map<string, number>();
  const loaded = new Map<string, number>();
  const report = (file: string) => {
    let l = 0, t = 0;
    for (const f of files) { l += loaded.get(f) ?? 0; t += sizes.get(f) ?? 0; }
    onProgress({ loaded: l, total: Math.max(t, l), file });
  };
  const all = new AbortController();
  const buffers = await Promise.all(files.map(async (file, i) => {
    const url = urls[i];
    try {
      const data = await fetchBinary(url, fetchFn, (got, size) => {
        if (size) sizes.set(file, size);
        loaded.set(file, got);
        report(file);
      }, { ...limits, maxBytes: caps[i], signal: all.signal });
      await verifySha256(data, hashes[i], url);
      return data;
    } catch (e) {
      all.abort(); // one file failed: the model cannot load, stop the other downloads
      throw e;
    }
  }));
  const graphs = Object.fromEntries(GRAPH_NAMES.map((g, i) => [g, buffers[i]])) as Record<GraphName, ArrayBuffer>;
  return { baseUrl: base, manifest, graphs, template: buffers[buffers.length - 1] };
}

const mb = (n: number) => `${(n / 1e6).toFixed(1)} MB`;
const secs = (ms: number) => (ms >= 1000 ? `${Math.round(ms / 1000)} s` : `${ms} ms`);

/** A failure worth another try: the network, not the file. */
class Retryable extends FacePolicyError {}

export interface FetchOptions extends Partial<DownloadLimits> {
  /** Largest body accepted, bytes. */
  maxBytes?: number;
  /** Aborts the download (another file failed). */
  signal?: AbortSignal;
  /**
   * A body shorter or longer than its Content-Length is a cut download (default true). The
   * manifest is checked by parsing it instead (a rewritten one may keep a stale length).
   */
  exactLength?: boolean;
}

/**
 * Reads a response body while reporting progress: refused before reading when Content-Length
 * exceeds `maxBytes`, aborted when the bytes do; a stall (no bytes for `stallMs`), the overall
 * timeout, a cut download or a 5xx is retried `retries` times. Every error names the URL.
 */
export async function fetchBinary(
  url: string,
  fetchFn: typeof fetch,
  onChunk: (loaded: number, total: number) => void,
  opts: FetchOptions = {},
): Promise<ArrayBuffer> {
  const o = { ...DEFAULT_LIMITS, maxBytes: DEFAULT_LIMITS.maxGraphBytes, ...opts };
  for (let attempt = 0; ; attempt++) {
    try {
      return await fetchOnce(url, fetchFn, onChunk, o);
    } catch (e) {
      if (!(e instanceof Retryable) || attempt >= o.retries || o.signal?.aborted) {
        if (e instanceof Retryable) {
          throw new FacePolicyError(e.code, `${e.message}${o.retries ? ` (tried ${attempt + 1} times)` : ''}. Check the connection and reload the page.`);
        }
        throw e;
      }
      onChunk(0, 0);
      await new Promise((r) => setTimeout(r, o.retryDelayMs * 2 ** attempt));
    }
  }
}

async function fetchOnce(url: string, fetchFn: typeof fetch, onChunk: (loaded: number, total: number) => void, o: DownloadLimits & { maxBytes: number; signal?: AbortSignal; exactLength?: boolean }): Promise<ArrayBuffer> {
  const abort = new AbortController();
  let why: FacePolicyError | undefined;
  const stop = (err: FacePolicyError) => { why ??= err; abort.abort(); };
  // A fetch (or body) that ignores the signal still cannot hold the download past a stall.
  const aborted = new Promise<never>((_, reject) => abort.signal.addEventListener('abort', () => reject(why)));
  aborted.catch(() => {});
  const onOuter = () => stop(new FacePolicyError('model-load-failed', `The download of ${url} was stopped.`));
  o.signal?.addEventListener('abort', onOuter);
  let got = 0;
  let stall: ReturnType<typeof setTimeout> | undefined;
  const armStall = () => {
    clearTimeout(stall);
    stall = setTimeout(() => stop(new Retryable('download-stalled',
      `The download of ${url} stalled: no bytes for ${secs(o.stallMs)} after ${mb(got)}`)), o.stallMs);
  };
  const timeout = setTimeout(() => stop(new Retryable('download-stalled',
    `The download of ${url} took longer than ${secs(o.timeoutMs)} (${mb(got)} arrived)`)), o.timeoutMs);
  armStall();
  try {
    let res: Response;
    try {
      res = await Promise.race([fetchFn(url, { signal: abort.signal }), aborted]);
    } catch (e) {
      if (why) throw why;
      throw new Retryable('model-load-failed', `Could not fetch ${url}: ${(e as Error).message}. Is the server running?`);
    }
    if (!res.ok) {
      const msg = `Could not fetch ${url}: HTTP ${res.status} ${res.statusText}`;
      if (res.status >= 500) throw new Retryable('model-load-failed', msg);
      throw new FacePolicyError('model-load-failed', `${msg}. Check that the model folder exists and was exported completely.`);
    }
    const total = Number(res.headers.get('Content-Length') ?? 0);
    const tooLarge = (n: string) => new FacePolicyError('file-too-large',
      `${url} is ${n}, more than the ${mb(o.maxBytes)} a model file may have here. It is not a model this app can run (or not a model file at all); re-export the model or check the server.`);
    if (total > o.maxBytes) {
      void res.body?.cancel().catch(() => {});
      throw tooLarge(mb(total));
    }
    if (!res.body) {
      const buf = await res.arrayBuffer();
      if (buf.byteLength > o.maxBytes) throw tooLarge(mb(buf.byteLength));
      onChunk(buf.byteLength, buf.byteLength);
      return buf;
    }
    const reader = res.body.getReader();
    const chunks: Uint8Array[] = [];
    for (;;) {
      let r: ReadableStreamReadResult<Uint8Array>;
      try {
        r = await Promise.race([reader.read(), aborted]);
      } catch (e) {
        if (why) { void reader.cancel().catch(() => {}); throw why; }
        throw new Retryable('model-load-failed', `The download of ${url} was cut after ${mb(got)}${total ? ` of ${mb(total)}` : ''}: ${(e as Error).message}`);
      }
      if (why) { void reader.cancel().catch(() => {}); throw why; }
      if (r.done) break;
      got += r.value.byteLength;
      if (got > o.maxBytes) {
        void reader.cancel().catch(() => {});
        throw tooLarge(`over ${mb(got - r.value.byteLength)} and still arriving`);
      }
      chunks.push(r.value);
      armStall();
      onChunk(got, total);
    }
    // Content-Length counts the encoded bytes of a compressed response: only identity is compared.
    const encoded = (res.headers.get('Content-Encoding') ?? 'identity').toLowerCase() !== 'identity';
    if (total && got !== total && !encoded && o.exactLength !== false) {
      throw new Retryable('model-load-failed', `${url} arrived incomplete (${got} of ${total} bytes)`);
    }
    const out = new Uint8Array(got);
    let off = 0;
    for (const c of chunks) { out.set(c, off); off += c.byteLength; }
    return out.buffer;
  } finally {
    clearTimeout(stall);
    clearTimeout(timeout);
    o.signal?.removeEventListener('abort', onOuter);
  }
}

export async function sha256Hex(data: ArrayBuffer): Promise<string> {
  const digest = await crypto.subtle.digest('SHA-256', data);
  return Array.from(new Uint8Array(digest), (b) => b.toString(16).padStart(2, '0')).join('');
}

export async function verifySha256(data: ArrayBuffer, expected: string, url: string): Promise<void> {
  const actual = await sha256Hex(data);
  if (actual !== expected) {
    throw new FacePolicyError('hash-mismatch',
      `${url} failed its integrity check: sha256 ${actual.slice(0, 16)}… but the manifest expects ${expected.slice(0, 16)}…. ` +
      'The file is corrupt or from another export; re-export or re-download the model folder.');
  }
}
