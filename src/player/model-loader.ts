import { FacePolicyError } from '../core/errors';
import { modelFiles, readArticulationWeights, readClosurePose, validateManifest, type GraphName, type Manifest } from '../core/manifest';
import { cacheKey, ModelCache } from './model-cache';
import { checkModelFolder, resolveModelFile } from './model-paths';
import { verifySha256 } from './sha256';

export { sha256Hex, verifySha256 } from './sha256';

/** Where a load's model files came from: Cache Storage, or the network (and why). */
export interface CacheReport {
  /** Cache Storage was used; when false, `reason` says why not (every file came from the network). */
  available: boolean;
  reason?: string;
  /** Files (manifest paths) taken from Cache Storage after their sha256 matched, and their bytes. */
  fromCache: string[];
  bytesFromCache: number;
  /** Files downloaded, and their bytes. */
  fromNetwork: string[];
  bytesFromNetwork: number;
  /** Cached copies refused because their sha256 was not the manifest's (fetched again). */
  rejected: string[];
}

export interface LoadedModel {
  baseUrl: string;
  manifest: Manifest;
  /** The three graphs, and a guided model's closure detector (closure.onnx). */
  graphs: Record<GraphName, ArrayBuffer> & { closure?: ArrayBuffer };
  template: ArrayBuffer;
  /** A guided model's sealed-lips pose (closure.bin: vertex_count x [x, y, z, weight]). */
  closurePose?: Float32Array;
  /** The articulation weights of a model with a gain (articulation.bin: one float32 per vertex). */
  articulationWeights?: Float32Array;
  /** Where the files came from (absent for a model built by other means than loadModel). */
  cache?: CacheReport;
}

export interface LoadProgress {
  loaded: number;
  total: number;
  file: string;
  /** Of `loaded`, the bytes taken from Cache Storage (hash-checked), not downloaded. */
  fromCache?: number;
  /** Whether Cache Storage is in use for this load, and if not, why (the files then come from the network). */
  cache?: CacheStatus;
}

export interface CacheStatus {
  available: boolean;
  reason?: string;
  /** Cached copies refused so far because their sha256 was not the manifest's (fetched again). */
  rejected: string[];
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
  /**
   * Where graphs and template are kept between visits: a ModelCache, or false for none. Default:
   * the page's Cache Storage (none where it is missing, e.g. in Node).
   */
  cache?: ModelCache | false;
}

/**
 * Fetches a model folder: the manifest (always from the server), then every graph and the
 * template (and a guided model's closure.onnx and closure.bin, and a gained model's
 * articulation.bin), from Cache Storage when a copy with the manifest's sha256 is there, else from the
 * network; every file is checked against the manifest's sha256 before anything uses it, a
 * cached one too. Every download is capped in size (before it is buffered), watched for stalls
 * and timed out, and retried when the network failed it; the first file that fails stops the
 * others. The hash is SubtleCrypto's over the capped buffer. Downloads are stored in the cache
 * in the background, and the folder's entries from older exports are deleted.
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
  // Opened while the manifest downloads; the manifest itself is revalidated with the server every time.
  const opening = opts.cache === false ? Promise.resolve(ModelCache.off('caching is turned off')) : opts.cache ? Promise.resolve(opts.cache) : ModelCache.open();
  const text = new TextDecoder().decode(await fetchBinary(manifestUrl, fetchFn, () => {}, { ...limits, maxBytes: limits.maxFileBytes, exactLength: false, requestCache: 'no-cache' }));
  let raw: unknown;
  try {
    raw = JSON.parse(text);
  } catch (e) {
    throw new FacePolicyError('manifest-invalid', `${manifestUrl} is not valid JSON: ${(e as Error).message}`);
  }
  const manifest = validateManifest(raw, manifestUrl);
  const needed = modelFiles(manifest);
  const fields = needed.map((f) => f.field);
  const files = needed.map((f) => f.file);
  const hashes = needed.map((f) => f.sha256);
  const caps = needed.map((f) => (f.graph ? limits.maxGraphBytes : limits.maxFileBytes));
  // Resolved (and refused) before any file is fetched.
  const urls = files.map((file, i) => resolveModelFile(base, fields[i], file, manifestUrl));
  const cache = await opening;
  const report: CacheReport = { available: cache.available, reason: cache.unavailable, fromCache: [], bytesFromCache: 0, fromNetwork: [], bytesFromNetwork: 0, rejected: [] };
  // Sizes are known only from Content-Length (or the cached copy); until every file has started, the bar grows.
  const sizes = new Map<string, number>();
  const loaded = new Map<string, number>();
  const progress = (file: string) => {
    let l = 0, t = 0;
    for (const f of files) { l += loaded.get(f) ?? 0; t += sizes.get(f) ?? 0; }
    onProgress({
      loaded: l, total: Math.max(t, l), file, fromCache: report.bytesFromCache,
      cache: { available: report.available, ...(report.reason ? { reason: report.reason } : {}), rejected: [...report.rejected] },
    });
  };
  const all = new AbortController();
  const buffers = await Promise.all(files.map(async (file, i) => {
    const url = urls[i];
    try {
      const cached = await cache.get(url, hashes[i]);
      if (cached.kind === 'hit') {
        const n = cached.bytes.byteLength;
        if (n > caps[i]) throw new FacePolicyError('file-too-large', `The cached copy of ${url} is ${mb(n)}, more than the ${mb(caps[i])} a model file may have here. It is not a model this app can run; re-export the model.`);
        sizes.set(file, n);
        loaded.set(file, n);
        report.fromCache.push(file);
        report.bytesFromCache += n;
        progress(file);
        return cached.bytes;
      }
      if (cached.kind === 'rejected') report.rejected.push(file);
      const data = await fetchBinary(url, fetchFn, (got, size) => {
        if (size) sizes.set(file, size);
        loaded.set(file, got);
        progress(file);
      }, {
        ...limits, maxBytes: caps[i], signal: all.signal,
        // A refused copy may also sit in the HTTP cache: ask the server.
        requestCache: cached.kind === 'miss' ? undefined : 'no-cache',
      });
      await verifySha256(data, hashes[i], url);
      report.fromNetwork.push(file);
      report.bytesFromNetwork += data.byteLength;
      cache.put(url, hashes[i], data);
      return data;
    } catch (e) {
      all.abort(); // one file failed: the model cannot load, stop the other downloads
      throw e;
    }
  }));
  cache.evict(base, new Set(urls.map((u, i) => cacheKey(u, hashes[i]))));
  const byKey = new Map(needed.map((f, i) => [f.key, buffers[i]]));
  const graphs = Object.fromEntries(needed.filter((f) => f.graph).map((f) => [f.key, byKey.get(f.key)])) as LoadedModel['graphs'];
  const pose = byKey.get('closure_pose');
  const closurePose = pose ? readClosurePose(manifest, pose, urls[needed.findIndex((f) => f.key === 'closure_pose')]) : undefined;
  const gainWeights = byKey.get('articulation_weights');
  const articulationWeights = gainWeights
    ? readArticulationWeights(gainWeights, manifest.vertex_count, urls[needed.findIndex((f) => f.key === 'articulation_weights')])
    : undefined;
  return {
    baseUrl: base, manifest, graphs, template: byKey.get('template')!, ...(closurePose ? { closurePose } : {}),
    ...(articulationWeights ? { articulationWeights } : {}), cache: report,
  };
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
  /** The request's HTTP cache mode (the manifest: 'no-cache', always revalidated with the server). */
  requestCache?: RequestCache;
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

async function fetchOnce(url: string, fetchFn: typeof fetch, onChunk: (loaded: number, total: number) => void, o: DownloadLimits & { maxBytes: number; signal?: AbortSignal; exactLength?: boolean; requestCache?: RequestCache }): Promise<ArrayBuffer> {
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
      res = await Promise.race([fetchFn(url, o.requestCache ? { signal: abort.signal, cache: o.requestCache } : { signal: abort.signal }), aborted]);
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
