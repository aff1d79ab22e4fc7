import { FacePolicyError } from './errors';

/**
 * Where a model folder's files may come from. Every file a manifest names (graphs, template,
 * golden vectors, the `files` table) must be a plain relative path inside the model folder:
 * no `..` (also not percent-encoded), no absolute URL or path, no `//host`, no backslash, no
 * scheme (`data:`, `blob:`, `javascript:` …), no query or fragment. (The URLs themselves, and
 * the model folder's origin, are checked in src/player/model-paths.ts: this core has no URL.)
 */
const MAX_PATH = 512;

/** Why `value` is not a path inside the model folder, or undefined when it is one. */
export function modelPathProblem(value: unknown): string | undefined {
  if (typeof value !== 'string') return `is not a string (got ${JSON.stringify(value) ?? typeof value})`;
  if (value.length === 0) return 'is empty';
  if (value.length > MAX_PATH) return `is ${value.length} characters long (at most ${MAX_PATH})`;
  // Percent-decoding is what a server does with the path: check what it would see, every layer.
  let decoded = value;
  for (let i = 0; i < 4 && decoded.includes('%'); i++) {
    let next: string;
    try {
      next = decodeURIComponent(decoded);
    } catch {
      return 'holds a malformed percent escape';
    }
    if (next === decoded) break;
    decoded = next;
  }
  const shown = decoded === value ? '' : ` (decoded: ${JSON.stringify(decoded)})`;
  for (const v of new Set([value, decoded])) {
    // eslint-disable-next-line no-control-regex
    if (/[\u0000-\u001f\u007f]/.test(v)) return `holds a control character${shown}`;
    if (v.includes('\\')) return `holds a backslash${shown}`;
    if (/^[a-z][a-z0-9+.-]*:/i.test(v)) return `is a URL with a scheme (${v.slice(0, v.indexOf(':') + 1)})${shown}, not a path in the model folder`;
    if (v.includes(':')) return `holds a colon${shown}`;
    if (v.startsWith('//')) return `is a protocol-relative URL (//host)${shown}`;
    if (v.startsWith('/')) return `is an absolute path${shown}`;
    if (/[?#]/.test(v)) return `holds a query or fragment (? or #)${shown}`;
    const segments = v.split('/');
    if (segments.some((s) => s === '..')) return `climbs out of the model folder (..)${shown}`;
    if (segments.some((s) => s === '.' || s === '')) return `has an empty or "." path segment${shown}`;
  }
  return undefined;
}

/** Throws a `manifest-invalid` error naming the manifest field when `value` is not a path inside the folder. */
export function checkModelPath(field: string, value: unknown, manifestUrl: string): string {
  const problem = modelPathProblem(value);
  if (problem) {
    throw new FacePolicyError('manifest-invalid',
      `${manifestUrl}: ${field} is ${JSON.stringify(value)}, which ${problem}. A model folder's files must be plain relative ` +
      'paths inside the folder (like "denoiser.onnx" or "golden/index.json"). Re-export the model, or fix the manifest.');
  }
  return value as string;
}
