import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { modelFiles, validateManifest } from '../../src/core/manifest';
import { cacheKey, cacheWritesSettled, ModelCache, parseCacheKey, staleKeys } from '../../src/player/model-cache';
import { loadModel, sha256Hex, type CacheStatus } from '../../src/player/model-loader';
import { MODEL_DIR, readBuffer, shippedManifest as raw } from './golden';

// The decisions of the model cache (what is used, refused, fetched again, evicted), through
// loadModel over the real default model. Node has no Cache Storage: MemoryCaches below is the
// part of its API the cache uses, storing Responses as the browser's does (tests/e2e/startup.spec.ts
// runs the same paths on Chromium's real one).

const BASE = 'http://localhost/models/default/';

class MemoryCache {
  readonly entries = new Map<string, { body: ArrayBuffer; headers: Headers }>();
  failPuts?: Error;
  async match(key: string): Promise<Response | undefined> {
    const e = this.entries.get(key);
    return e && new Response(e.body.slice(0), { headers: e.headers });
  }
  async put(key: string, res: Response): Promise<void> {
    if (this.failPuts) throw this.failPuts;
    this.entries.set(key, { body: await res.arrayBuffer(), headers: res.headers });
  }
  async delete(key: string): Promise<boolean> {
    return this.entries.delete(key);
  }
  async keys(): Promise<Request[]> {
    return [...this.entries.keys()].map((k) => new Request(k));
  }
}

class MemoryCaches {
  readonly cache = new MemoryCache();
  openError?: Error;
  async open(): Promise<Cache> {
    if (this.openError) throw this.openError;
    return this.cache as unknown as Cache;
  }
}


/** fetch() over the model folder on disk, recording what was asked for; `export2` is a newer export of perception.onnx. */
function diskFetch(seen: string[], export2?: Uint8Array<ArrayBuffer>): typeof fetch {
  return (async (input: RequestInfo | URL) => {
    const rel = decodeURIComponent(new URL(String(input)).pathname).replace(/^\/models\/default\//, '');
    seen.push(rel);
    if (rel === 'manifest.json' && export2) {
      const m = raw();
      m.files[m.graphs.perception.file] = await sha256Hex(export2.slice().buffer);
      return new Response(JSON.stringify(m));
    }
    const buf = rel === 'perception.onnx' && export2 ? export2 : new Uint8Array(readBuffer(resolve(MODEL_DIR, rel)));
    return new Response(buf, { headers: { 'Content-Length': String(buf.length) } });
  }) as typeof fetch;
}

async function load(caches: MemoryCaches, seen: string[], export2?: Uint8Array<ArrayBuffer>) {
  const model = await loadModel(BASE, undefined, diskFetch(seen, export2), { cache: await ModelCache.open(caches as unknown as CacheStorage) });
  expect(await cacheWritesSettled()).toEqual([]);
  return model;
}

/** The files the shipped model needs besides its manifest (a guided model's closure.onnx and closure.bin too). */
const MODEL_FILES = modelFiles(validateManifest(raw(), 'manifest.json')).map((f) => f.file);

describe('model cache', () => {
  it('serves a repeat visit from the cache, fetching only the manifest', async () => {
    const caches = new MemoryCaches();
    const first: string[] = [];
    const a = await load(caches, first);
    expect(first.sort()).toEqual(['manifest.json', ...MODEL_FILES].sort());
    expect(a.cache).toMatchObject({ available: true, fromCache: [], rejected: [] });
    expect(caches.cache.entries.size).toBe(MODEL_FILES.length);

    const second: string[] = [];
    const b = await load(caches, second);
    expect(second).toEqual(['manifest.json']);
    expect(b.cache!.fromCache.sort()).toEqual([...MODEL_FILES].sort());
    expect(b.cache!.bytesFromCache).toBe(a.cache!.bytesFromNetwork);
    expect(await sha256Hex(b.graphs.denoiser)).toBe(b.manifest.files[b.manifest.graphs.denoiser.file]);
  });

  it('refuses a cached copy whose bytes changed, fetches it again and stores the good one', async () => {
    const caches = new MemoryCaches();
    await load(caches, []);
    const key = [...caches.cache.entries.keys()].find((k) => k.includes('denoiser.onnx'))!;
    const entry = caches.cache.entries.get(key)!;
    const bad = new Uint8Array(entry.body.slice(0));
    bad[bad.length - 1] ^= 1;
    caches.cache.entries.set(key, { ...entry, body: bad.buffer });

    const seen: string[] = [];
    const m = await load(caches, seen);
    expect(seen.sort()).toEqual(['denoiser.onnx', 'manifest.json']);
    expect(m.cache!.rejected).toEqual(['denoiser.onnx']);
    expect(await sha256Hex(m.graphs.denoiser)).toBe(m.manifest.files['denoiser.onnx']);
    expect(await sha256Hex(caches.cache.entries.get(key)!.body)).toBe(m.manifest.files['denoiser.onnx']);

    const again: string[] = [];
    await load(caches, again);
    expect(again).toEqual(['manifest.json']);
  });

  it('fetches a file again when the manifest names a new hash, and evicts the old copy', async () => {
    const caches = new MemoryCaches();
    await load(caches, []);
    const next = new Uint8Array(readBuffer(resolve(MODEL_DIR, 'perception.onnx')));
    next[next.length - 1] ^= 1; // a re-export with other bytes (the manifest names their hash)
    const seen: string[] = [];
    const m = await load(caches, seen, next);
    expect(seen.sort()).toEqual(['manifest.json', 'perception.onnx']);
    expect(m.cache!.fromNetwork).toEqual(['perception.onnx']);
    const perception = [...caches.cache.entries.keys()].filter((k) => k.includes('perception.onnx'));
    expect(perception).toEqual([cacheKey(`${BASE}perception.onnx`, await sha256Hex(next.slice().buffer))]);
    expect(caches.cache.entries.size).toBe(MODEL_FILES.length);
  });

  it('falls back to the network and says why when Cache Storage cannot be opened', async () => {
    const caches = new MemoryCaches();
    caches.openError = new DOMException('The operation is insecure.', 'SecurityError');
    const seen: string[] = [];
    const progress: CacheStatus[] = [];
    const m = await loadModel(BASE, (p) => progress.push(p.cache!), diskFetch(seen), { cache: await ModelCache.open(caches as unknown as CacheStorage) });
    expect(seen.sort()).toEqual(['manifest.json', ...MODEL_FILES].sort());
    expect(m.cache).toMatchObject({ available: false, reason: expect.stringMatching(/Cache Storage could not be opened \(SecurityError: The operation is insecure\.\)/) });
    expect(progress.at(-1)).toEqual({ available: false, reason: m.cache!.reason, rejected: [] });
  });

  it('says so where the page has no Cache Storage at all', async () => {
    const cache = await ModelCache.open(undefined);
    expect(cache.available).toBe(false);
    expect(cache.unavailable).toMatch(/no Cache Storage \(it needs https or localhost\)/);
  });

  it('still loads when storing fails (storage quota), and reports the failed writes', async () => {
    const caches = new MemoryCaches();
    caches.cache.failPuts = new DOMException('Quota exceeded.', 'QuotaExceededError');
    const m = await loadModel(BASE, undefined, diskFetch([]), { cache: await ModelCache.open(caches as unknown as CacheStorage) });
    expect(m.cache!.fromNetwork.sort()).toEqual([...MODEL_FILES].sort());
    const failures = await cacheWritesSettled();
    expect(failures).toHaveLength(MODEL_FILES.length);
    expect(failures[0]).toMatch(/QuotaExceededError/);
  });
});

describe('cache keys', () => {
  it('round-trips a file URL and its hash', () => {
    const key = cacheKey(`${BASE}denoiser.onnx`, 'ab12');
    expect(parseCacheKey(key)).toEqual({ url: `${BASE}denoiser.onnx`, sha256: 'ab12' });
  });

  it('evicts only the same folder\'s entries that the manifest no longer names', () => {
    const keep = cacheKey(`${BASE}denoiser.onnx`, 'new');
    const old = cacheKey(`${BASE}denoiser.onnx`, 'old');
    const gone = cacheKey(`${BASE}extra.onnx`, 'x');
    const other = cacheKey('http://localhost/models/other/denoiser.onnx', 'old');
    const prefixTwin = cacheKey('http://localhost/models/default-2/denoiser.onnx', 'old');
    expect(staleKeys([keep, old, gone, other, prefixTwin], BASE, new Set([keep]))).toEqual([old, gone]);
  });
});
