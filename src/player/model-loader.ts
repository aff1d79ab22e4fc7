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

/**
 * Fetches a model folder: the manifest, then every graph and the template, each checked against
 * the manifest's sha256 before anything uses it.
 */
export interface LoadOptions {
  /** Load a model folder from another origin than the page's (default false: same origin only). */
  allowCrossOrigin?: boolean;
}

export async function loadModel(
  baseUrl: string,
  onProgress: (p: LoadProgress) => void = () => {},
  fetchFn: typeof fetch = fetch,
  opts: LoadOptions = {},
): Promise<LoadedModel> {
  const base = baseUrl.endsWith('/') ? baseUrl : `${baseUrl}/`;
  checkModelFolder(base, globalThis.location?.href, opts.allowCrossOrigin ?? false);
  const manifestUrl = `${base}manifest.json`;
  const text = await (await request(manifestUrl, fetchFn)).text();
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
  const buffers = await Promise.all(files.map(async (file, i) => {
    const url = urls[i];
    const data = await fetchBinary(url, fetchFn, (got, size) => {
      if (size) sizes.set(file, size);
      loaded.set(file, got);
      report(file);
    });
    await verifySha256(data, hashes[i], url);
    return data;
  }));
  const graphs = Object.fromEntries(GRAPH_NAMES.map((g, i) => [g, buffers[i]])) as Record<GraphName, ArrayBuffer>;
  return { baseUrl: base, manifest, graphs, template: buffers[buffers.length - 1] };
}

async function request(url: string, fetchFn: typeof fetch): Promise<Response> {
  let res: Response;
  try {
    res = await fetchFn(url);
  } catch (e) {
    throw new FacePolicyError('model-load-failed', `Could not fetch ${url}: ${(e as Error).message}. Is the server running?`);
  }
  if (!res.ok) {
    throw new FacePolicyError('model-load-failed',
      `Could not fetch ${url}: HTTP ${res.status} ${res.statusText}. Check that the model folder exists and was exported completely.`);
  }
  return res;
}

/** Reads a response body while reporting progress. */
export async function fetchBinary(
  url: string,
  fetchFn: typeof fetch,
  onChunk: (loaded: number, total: number) => void,
): Promise<ArrayBuffer> {
  const res = await request(url, fetchFn);
  const total = Number(res.headers.get('Content-Length') ?? 0);
  if (!res.body) {
    const buf = await res.arrayBuffer();
    onChunk(buf.byteLength, buf.byteLength);
    return buf;
  }
  const reader = res.body.getReader();
  const chunks: Uint8Array[] = [];
  let got = 0;
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    chunks.push(value);
    got += value.byteLength;
    onChunk(got, total);
  }
  if (total && got !== total) {
    throw new FacePolicyError('model-load-failed', `${url} arrived incomplete (${got} of ${total} bytes). Reload the page.`);
  }
  const out = new Uint8Array(got);
  let o = 0;
  for (const c of chunks) { out.set(c, o); o += c.byteLength; }
  return out.buffer;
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
