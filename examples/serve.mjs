#!/usr/bin/env node
/**
 * A small static server for the embedding examples, sending the strict Content-Security-Policy
 * the library is built to work under (docs/embedding.md explains each directive) and, unless
 * --no-isolation, the COOP/COEP headers that make the page cross-origin isolated (WASM threads).
 *
 *   npm run build:lib && node examples/serve.mjs [--port 4180] [--no-isolation]
 *   → http://localhost:4180/examples/two-faces/
 *
 * It serves only /examples/, /dist-lib/ and /models/ (FACEPOLICY_MODELS_DIR moves the latter).
 */
import { createServer } from 'node:http';
import { createReadStream, existsSync, statSync } from 'node:fs';
import { extname, resolve, sep } from 'node:path';
import { fileURLToPath } from 'node:url';

const root = resolve(fileURLToPath(import.meta.url), '../..');

/**
 * No 'unsafe-eval', no 'unsafe-inline', no blob: or data:. 'wasm-unsafe-eval' lets WebAssembly
 * compile (onnxruntime-web, the meshopt decoder). Workers fall back to script-src 'self'.
 */
export const CSP = [
  "default-src 'self'",
  "script-src 'self' 'wasm-unsafe-eval'",
  "style-src 'self'",
  "object-src 'none'",
  "base-uri 'self'",
  "form-action 'none'",
].join('; ');

const ISOLATION = {
  'Cross-Origin-Opener-Policy': 'same-origin',
  'Cross-Origin-Embedder-Policy': 'require-corp',
};

const TYPES = {
  '.html': 'text/html; charset=utf-8',
  '.js': 'text/javascript; charset=utf-8',
  '.mjs': 'text/javascript; charset=utf-8',
  '.css': 'text/css; charset=utf-8',
  '.json': 'application/json',
  '.wasm': 'application/wasm',
  '.onnx': 'application/octet-stream',
  '.bin': 'application/octet-stream',
  '.glb': 'model/gltf-binary',
  '.wav': 'audio/wav',
  '.mp3': 'audio/mpeg',
  '.ogg': 'audio/ogg',
  '.txt': 'text/plain; charset=utf-8',
  '.md': 'text/plain; charset=utf-8',
};

/** What a CDN sends so that pages on other origins may load its files (also under COEP). */
const CORS = {
  'Access-Control-Allow-Origin': '*',
  'Cross-Origin-Resource-Policy': 'cross-origin',
};

/**
 * Starts the server. `mounts` maps URL prefixes to folders; `csp` can be swapped to try another
 * policy; `cors` serves the files as a CDN does, to pages of any origin. Resolves with the server
 * and its base URL.
 */
export function serve({ port = 4180, host = '127.0.0.1', isolate = true, csp = CSP, mounts = {}, cors = false } = {}) {
  const dirs = {
    '/examples/': resolve(root, 'examples'),
    '/dist-lib/': resolve(root, 'dist-lib'),
    '/models/': resolve(root, process.env.FACEPOLICY_MODELS_DIR ?? 'models'),
    ...mounts,
  };
  const server = createServer((req, res) => {
    const headers = { 'Content-Security-Policy': csp, 'Cache-Control': 'no-cache', ...(isolate ? ISOLATION : {}), ...(cors ? CORS : {}) };
    let url;
    try {
      url = decodeURIComponent((req.url ?? '/').split('?')[0]);
    } catch {
      // A malformed escape (%E0%A4%A) is the client's error: answer it and keep serving the rest.
      res.writeHead(400, { ...headers, 'Content-Type': 'text/plain; charset=utf-8' });
      res.end('bad request: the URL has a malformed percent-escape');
      return;
    }
    const prefix = Object.keys(dirs).find((p) => url.startsWith(p));
    let file = prefix ? resolve(dirs[prefix], url.slice(prefix.length)) : '';
    if (file && existsSync(file) && statSync(file).isDirectory()) file = resolve(file, 'index.html');
    if (!prefix || !(file + sep).startsWith(dirs[prefix] + sep) || !existsSync(file) || !statSync(file).isFile()) {
      res.writeHead(404, { ...headers, 'Content-Type': 'text/plain; charset=utf-8' });
      res.end(`not found: ${url}`);
      return;
    }
    if (url.endsWith('/') === false && statSync(resolve(dirs[prefix], url.slice(prefix.length))).isDirectory()) {
      res.writeHead(301, { ...headers, Location: `${url}/` });
      res.end();
      return;
    }
    res.writeHead(200, {
      ...headers,
      'Content-Type': TYPES[extname(file)] ?? 'application/octet-stream',
      'Content-Length': String(statSync(file).size),
    });
    if (req.method === 'HEAD') return void res.end();
    createReadStream(file).pipe(res);
  });
  return new Promise((ok, fail) => {
    server.once('error', fail);
    server.listen(port, host, () => ok({ server, url: `http://${host}:${server.address().port}` }));
  });
}

if (process.argv[1] === fileURLToPath(import.meta.url)) {
  const args = process.argv.slice(2);
  const port = Number(args[args.indexOf('--port') + 1]) || 4180;
  if (!existsSync(resolve(root, 'dist-lib/facepolicy.js'))) {
    console.error('dist-lib/ is missing: run `npm run build:lib` first.');
    process.exit(1);
  }
  const { url } = await serve({ port, isolate: !args.includes('--no-isolation') });
  console.log(`${url}/examples/two-faces/  (${args.includes('--no-isolation') ? 'not ' : ''}cross-origin isolated, strict CSP)`);
}
