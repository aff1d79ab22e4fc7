import { FacePolicyError } from '../core/errors';
import { checkModelPath } from '../core/model-paths';

/**
 * The URL of a file in the model folder `base` (an absolute URL ending in "/"). Checked twice:
 * the path itself, then the resolved URL must still lie under `base`.
 */
export function resolveModelFile(base: string, field: string, value: unknown, manifestUrl = `${base}manifest.json`): string {
  const path = checkModelPath(field, value, manifestUrl);
  const url = new URL(path, base);
  const root = new URL(base);
  if (url.origin !== root.origin || !url.href.startsWith(root.href)) {
    throw new FacePolicyError('manifest-invalid', `${manifestUrl}: ${field} is ${JSON.stringify(value)}, which resolves to ${url.href}, outside the model folder ${root.href}.`);
  }
  return url.href;
}

/**
 * Checks the model folder's own URL: http(s) only, and the page's origin unless
 * `allowCrossOrigin`. `pageUrl` undefined (no page, as in Node): the origin is not compared.
 */
export function checkModelFolder(base: string, pageUrl: string | undefined, allowCrossOrigin: boolean): void {
  let url: URL;
  try {
    url = new URL(base);
  } catch {
    throw new FacePolicyError('model-load-failed', `The model folder ${JSON.stringify(base)} is not a URL.`);
  }
  const page = pageUrl ? new URL(pageUrl) : undefined;
  const webPage = page && (page.protocol === 'http:' || page.protocol === 'https:');
  if (url.protocol !== 'http:' && url.protocol !== 'https:' && !(page && url.protocol === page.protocol && !webPage)) {
    throw new FacePolicyError('model-load-failed', `The model folder ${base} is a ${url.protocol} URL: a model folder must be served over http or https.`);
  }
  if (page && webPage && url.origin !== page.origin && !allowCrossOrigin) {
    throw new FacePolicyError('model-load-failed',
      `The model folder ${base} is on another origin (${url.origin}) than this page (${page.origin}). ` +
      'Cross-origin model folders load only when the page opts in: the allowCrossOrigin option (the allow-cross-origin attribute of <face-policy>).');
  }
}
