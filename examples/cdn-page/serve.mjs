#!/usr/bin/env node
/**
 * Serves the import-map examples (examples/cdn-page/, examples/second-avatar/) as a CDN would
 * serve the files: dist-lib/ (the library's one module file and its runtime files), three.js at
 * /three/, the model folders at /models/. Every response carries the strict Content-Security-Policy
 * of examples/serve.mjs plus the sha256 of the pages' inline import map in script-src: the only
 * inline script they have.
 *
 *   npm run build:lib && node examples/cdn-page/serve.mjs [--port 4181] [--no-isolation]
 *   → http://127.0.0.1:4181/examples/cdn-page/  and  …/examples/second-avatar/
 */
import { createHash } from 'node:crypto';
import { existsSync, readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { CSP, serve } from '../serve.mjs';

const root = resolve(fileURLToPath(import.meta.url), '../../..');
const PAGES = ['examples/cdn-page/index.html', 'examples/second-avatar/index.html'];

/** 'sha256-…' of each page's inline import map, exactly as the browser hashes it (its text content). */
export function importMapHashes() {
  const hashes = new Set();
  for (const page of PAGES) {
    const html = readFileSync(resolve(root, page), 'utf8');
    const found = html.match(/<script type="importmap">([\s\S]*?)<\/script>/);
    if (!found) throw new Error(`${page} has no <script type="importmap">`);
    hashes.add(`'sha256-${createHash('sha256').update(found[1]).digest('base64')}'`);
  }
  return [...hashes];
}

/** The strict policy with the import maps' hashes allowed. */
export function importMapCsp() {
  return CSP.replace("script-src 'self'", `script-src 'self' ${importMapHashes().join(' ')}`);
}

export function serveImportMapPages({ port = 4181, isolate = true, mounts = {} } = {}) {
  return serve({ port, isolate, csp: importMapCsp(), mounts: { '/three/': resolve(root, 'node_modules/three'), ...mounts } });
}

if (process.argv[1] === fileURLToPath(import.meta.url)) {
  const args = process.argv.slice(2);
  if (!existsSync(resolve(root, 'dist-lib/index.js'))) {
    console.error('dist-lib/ is missing: run `npm run build:lib` first.');
    process.exit(1);
  }
  const port = Number(args[args.indexOf('--port') + 1]) || 4181;
  const { url } = await serveImportMapPages({ port, isolate: !args.includes('--no-isolation') });
  console.log(`${url}/examples/cdn-page/\n${url}/examples/second-avatar/`);
}
