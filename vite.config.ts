import { defineConfig } from 'vitest/config';
import type { Plugin, Connect } from 'vite';
import { cpSync, createReadStream, existsSync, statSync } from 'node:fs';
import { resolve, sep } from 'node:path';

const root = import.meta.dirname;
/** The folder whose model folders are served at /models/ (FACEPOLICY_MODELS_DIR to try another). */
export const modelsDir = resolve(root, process.env.FACEPOLICY_MODELS_DIR ?? 'models');

// Cross-origin isolation is what lets onnxruntime-web use WASM threads (SharedArrayBuffer).
const isolationHeaders = {
  'Cross-Origin-Opener-Policy': 'same-origin',
  'Cross-Origin-Embedder-Policy': 'require-corp',
};

/**
 * Static assets are in public/, copied into the build by Vite itself: public/models links to
 * models/ (the training half's output) and public/vendor/basis to three.js's KTX2 transcoder
 * (fetched by fixed file names, so it cannot go through hashing). Model files are served here,
 * in dev and preview, straight from the models folder (the source of truth: a fresh export is
 * served without a rebuild; FACEPOLICY_MODELS_DIR names another one) and uncompressed: preview
 * gzips unknown types on the fly, and a 290 MB model took 25x longer to serve that way.
 */
function modelFiles(): Plugin {
  const middleware: Connect.NextHandleFunction = (req, res, next) => {
    const url = decodeURIComponent((req.url ?? '').split('?')[0]);
    if (!url.startsWith('/models/')) return next();
    const file = resolve(modelsDir, url.slice('/models/'.length));
    for (const [k, v] of Object.entries(isolationHeaders)) res.setHeader(k, v);
    if (!file.startsWith(modelsDir + sep) || !existsSync(file) || !statSync(file).isFile()) {
      res.statusCode = 404;
      return void res.end(`not found: ${url}`);
    }
    res.setHeader('Content-Type', file.endsWith('.json') ? 'application/json' : file.endsWith('.glb') ? 'model/gltf-binary' : 'application/octet-stream');
    res.setHeader('Content-Encoding', 'identity');
    res.setHeader('Content-Length', String(statSync(file).size));
    res.setHeader('Cache-Control', 'no-cache');
    if (req.method === 'HEAD') return void res.end();
    createReadStream(file).pipe(res);
  };
  let outDir = resolve(root, 'dist');
  return {
    name: 'facepolicy-model-files',
    configResolved(config) {
      outDir = resolve(config.root, config.build.outDir);
    },
    // Registered before Vite's own middlewares (including preview's compression).
    configureServer: (server) => void server.middlewares.use(middleware),
    configurePreviewServer: (server) => void server.middlewares.use(middleware),
    writeBundle() {
      // public/models is models/; a build for another models folder carries that one.
      if (modelsDir !== resolve(root, 'models')) cpSync(modelsDir, resolve(outDir, 'models'), { recursive: true, dereference: true });
    },
  };
}

export default defineConfig({
  plugins: [modelFiles()],
  server: { headers: isolationHeaders },
  preview: { headers: isolationHeaders },
  worker: { format: 'es' },
  optimizeDeps: { exclude: ['onnxruntime-web'] },
  build: { target: 'es2022', chunkSizeWarningLimit: 2048 },
  test: {
    include: ['tests/unit/**/*.test.ts'],
    environment: 'node',
    globalSetup: ['tests/unit/global-setup.ts'],
    testTimeout: 60_000,
    // A loaded 2-core machine can take longer than the default 10 s to create ORT sessions in a beforeAll.
    hookTimeout: 60_000,
    pool: 'forks',
    maxWorkers: 2,
  },
});
