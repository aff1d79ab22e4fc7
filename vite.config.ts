import { defineConfig } from 'vitest/config';
import type { Plugin, Connect } from 'vite';
import { createReadStream, existsSync, statSync, cpSync, mkdirSync } from 'node:fs';
import { resolve, extname, sep } from 'node:path';

const root = import.meta.dirname;
/** The folder whose model folders are served at /models/ (FACEPOLICY_MODELS_DIR to try another). */
export const modelsDir = resolve(root, process.env.FACEPOLICY_MODELS_DIR ?? 'models');

// Cross-origin isolation is what lets onnxruntime-web use WASM threads (SharedArrayBuffer).
const isolationHeaders = {
  'Cross-Origin-Opener-Policy': 'same-origin',
  'Cross-Origin-Embedder-Policy': 'require-corp',
};

const contentTypes: Record<string, string> = {
  '.json': 'application/json',
  '.onnx': 'application/octet-stream',
  '.data': 'application/octet-stream',
  '.bin': 'application/octet-stream',
  '.npy': 'application/octet-stream',
  '.glb': 'model/gltf-binary',
  '.gltf': 'model/gltf+json',
  '.ktx2': 'image/ktx2',
  '.wasm': 'application/wasm',
  '.js': 'text/javascript',
  '.txt': 'text/plain; charset=utf-8',
  '.md': 'text/plain; charset=utf-8',
};

/** Directories served as-is under a URL prefix, in dev and preview, and copied into the build. */
const staticDirs: { prefix: string; dir: string }[] = [
  // Model folders are the source of truth: a fresh export is served without rebuilding the app.
  { prefix: '/models/', dir: modelsDir },
  // KTX2Loader fetches the basis transcoder by fixed file names, so it cannot go through hashing.
  { prefix: '/vendor/basis/', dir: resolve(root, 'node_modules/three/examples/jsm/libs/basis') },
];

function serveStatic(): Connect.NextHandleFunction {
  return (req, res, next) => {
    const url = decodeURIComponent((req.url ?? '').split('?')[0]);
    const entry = staticDirs.find((d) => url.startsWith(d.prefix));
    if (!entry) return next();
    const file = resolve(entry.dir, url.slice(entry.prefix.length));
    if (!file.startsWith(entry.dir + sep) || !existsSync(file) || !statSync(file).isFile()) {
      res.statusCode = 404;
      res.setHeader('Content-Type', 'text/plain; charset=utf-8');
      res.end(`not found: ${url}`);
      return;
    }
    const size = statSync(file).size;
    for (const [k, v] of Object.entries(isolationHeaders)) res.setHeader(k, v);
    res.setHeader('Content-Type', contentTypes[extname(file)] ?? 'application/octet-stream');
    // Model files are already dense; on-the-fly gzip made a 290 MB model take 25x longer to serve.
    res.setHeader('Content-Encoding', 'identity');
    res.setHeader('Content-Length', String(size));
    res.setHeader('Cache-Control', 'no-cache');
    if (req.method === 'HEAD') return void res.end();
    createReadStream(file).pipe(res);
  };
}

function facePolicyAssets(): Plugin {
  let outDir = resolve(root, 'dist');
  let building = false;
  return {
    name: 'facepolicy-assets',
    configResolved(config) {
      outDir = resolve(config.root, config.build.outDir);
      // Vitest loads this config too (and closes a bundle); only a real build copies assets.
      building = config.command === 'build' && !process.env.VITEST;
    },
    // Registered before Vite's own middlewares (including preview's compression).
    configureServer(server) {
      server.middlewares.use(serveStatic());
    },
    configurePreviewServer(server) {
      server.middlewares.use(serveStatic());
    },
    closeBundle() {
      if (!building) return;
      // A deployable build carries its models and the transcoder.
      for (const { prefix, dir } of staticDirs) {
        if (!existsSync(dir)) continue;
        const target = resolve(outDir, prefix.slice(1));
        mkdirSync(target, { recursive: true });
        cpSync(dir, target, { recursive: true });
      }
    },
  };
}

export default defineConfig({
  plugins: [facePolicyAssets()],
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
    pool: 'forks',
    maxWorkers: 2,
  },
});
