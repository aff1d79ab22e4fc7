import { sha256Hex } from './sha256';

/**
 * The model files kept in Cache Storage between visits. The manifest is never cached (it names
 * the hashes); every graph and the template is stored under its URL plus the manifest's sha256,
 * so a new export (a new hash) is a different entry, and every cached copy is hashed again when
 * it is read: bytes whose sha256 is not the manifest's are deleted and fetched again, never used.
 *
 * Cache Storage is missing in insecure contexts (plain http on another host than localhost), and
 * opening or writing it can throw (private windows, storage quota): the cache then reports
 * itself unavailable, with the reason, and the model comes from the network as before.
 */
export const MODEL_CACHE_NAME = 'facepolicy-models-v1';

/** The query parameter of a cache key that holds the file's sha256 (keys are never fetched). */
const HASH_PARAM = 'facepolicy-sha256';

/** What became of a cached copy when it was asked for. */
export type CacheLookup =
  | { kind: 'hit'; bytes: ArrayBuffer }
  /** Nothing stored for this file and hash. */
  | { kind: 'miss' }
  /** Stored bytes whose sha256 is not the manifest's: deleted, to be fetched again. */
  | { kind: 'rejected'; actual: string }
  /** Reading failed (the entry is gone or storage broke): to be fetched again. */
  | { kind: 'unreadable'; reason: string };

/** The cache key of one model file at one hash. */
export function cacheKey(url: string, sha256: string): string {
  const u = new URL(url);
  u.searchParams.set(HASH_PARAM, sha256);
  return u.href;
}

/** The file URL a cache key stands for, and the hash it was stored under. */
export function parseCacheKey(key: string): { url: string; sha256: string | null } {
  const u = new URL(key);
  const sha256 = u.searchParams.get(HASH_PARAM);
  u.searchParams.delete(HASH_PARAM);
  return { url: u.href, sha256 };
}

/**
 * Keys to delete when `folder`'s current files are `current` (cache keys): every entry of the
 * same folder that is not one of them (an older export's files, or files the manifest no longer
 * names). Other folders' entries are left alone.
 */
export function staleKeys(stored: readonly string[], folder: string, current: ReadonlySet<string>): string[] {
  return stored.filter((key) => {
    if (current.has(key)) return false;
    const { url, sha256 } = parseCacheKey(key);
    return sha256 !== null && url.startsWith(folder);
  });
}

const message = (e: unknown) => (e instanceof Error ? `${e.name}: ${e.message}` : String(e));

/** Writes still in flight (a visit's downloads are stored after the model is handed on). */
const pending = new Set<Promise<void>>();
const writeFailures: string[] = [];

/**
 * Resolves once every cache write started so far has finished, with the writes that failed
 * (quota, storage errors) since the last call; tests wait on it before the next visit.
 */
export async function cacheWritesSettled(): Promise<string[]> {
  while (pending.size) await Promise.all([...pending]);
  return writeFailures.splice(0);
}

export class ModelCache {
  private constructor(private readonly cache: Cache | undefined, readonly unavailable: string | undefined) {}

  /** A cache that is never used, with the reason shown to the user. */
  static off(reason: string): ModelCache {
    return new ModelCache(undefined, reason);
  }

  /** Opens the model cache; never throws (an unusable Cache Storage gives an unavailable cache). */
  static async open(storage: CacheStorage | undefined = globalThis.caches): Promise<ModelCache> {
    if (!storage) return ModelCache.off('this page has no Cache Storage (it needs https or localhost)');
    try {
      return new ModelCache(await storage.open(MODEL_CACHE_NAME), undefined);
    } catch (e) {
      return ModelCache.off(`Cache Storage could not be opened (${message(e)})`);
    }
  }

  get available(): boolean {
    return this.cache !== undefined;
  }

  /** The stored copy of `url` if its bytes hash to `sha256`; a copy that does not is deleted. */
  async get(url: string, sha256: string): Promise<CacheLookup> {
    if (!this.cache) return { kind: 'miss' };
    const key = cacheKey(url, sha256);
    let bytes: ArrayBuffer;
    try {
      const res = await this.cache.match(key);
      if (!res) return { kind: 'miss' };
      bytes = await res.arrayBuffer();
    } catch (e) {
      await this.delete(key);
      return { kind: 'unreadable', reason: message(e) };
    }
    const actual = await sha256Hex(bytes);
    if (actual !== sha256) {
      await this.delete(key);
      return { kind: 'rejected', actual };
    }
    return { kind: 'hit', bytes };
  }

  /**
   * Stores bytes already checked against `sha256`, in the background: the load does not wait
   * for the write, and a failed write (quota) only means the next visit downloads again.
   */
  put(url: string, sha256: string, bytes: ArrayBuffer): void {
    const cache = this.cache;
    if (!cache) return;
    // The Response copies the bytes now: the caller may hand its buffer on (transfer it).
    const res = new Response(bytes, { headers: { 'Content-Type': 'application/octet-stream', 'Content-Length': String(bytes.byteLength) } });
    const write = cache.put(cacheKey(url, sha256), res).catch((e: unknown) => {
      writeFailures.push(`${url}: ${message(e)}`);
    });
    pending.add(write);
    void write.finally(() => pending.delete(write));
  }

  /** Deletes, in the background, the folder's entries that are not among `current` (cache keys). */
  evict(folder: string, current: ReadonlySet<string>): void {
    const cache = this.cache;
    if (!cache) return;
    const run = (async () => {
      const keys = (await cache.keys()).map((r) => r.url);
      await Promise.all(staleKeys(keys, folder, current).map((k) => cache.delete(k)));
    })().catch((e: unknown) => { writeFailures.push(`evicting ${folder}: ${message(e)}`); });
    pending.add(run);
    void run.finally(() => pending.delete(run));
  }

  private async delete(key: string): Promise<void> {
    try {
      await this.cache?.delete(key);
    } catch {
      // A copy that cannot even be deleted is still never used: it is re-checked on every read.
    }
  }
}
