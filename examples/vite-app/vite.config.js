import { cpSync } from 'node:fs';
import { createRequire } from 'node:module';
import { dirname, resolve } from 'node:path';
import { defineConfig } from 'vite';

// facepolicy fetches a few files by URL at run time (onnxruntime-web's .mjs/.wasm in ort/, the
// KTX2 transcoder in basis/): they cannot go through the bundler. This copies them from the
// installed package into public/facepolicy/, which Vite serves in dev and copies into the build;
// the face finds them there through its `assets` attribute (index.html).
function facepolicyRuntimeFiles() {
  const lib = resolve(dirname(createRequire(import.meta.url).resolve('facepolicy/package.json')), 'dist-lib');
  return {
    name: 'facepolicy-runtime-files',
    buildStart() {
      for (const dir of ['ort', 'basis']) cpSync(resolve(lib, dir), resolve(import.meta.dirname, 'public/facepolicy', dir), { recursive: true });
    },
  };
}

// Cross-origin isolation lets onnxruntime-web run WASM threads (without it: one thread, still works).
const isolation = { 'Cross-Origin-Opener-Policy': 'same-origin', 'Cross-Origin-Embedder-Policy': 'require-corp' };

export default defineConfig({
  plugins: [facepolicyRuntimeFiles()],
  // Keeps onnxruntime-web's WASM and WebGPU builds chunks of their own, loaded on demand (the default
  // 'iife' inlines both into the worker).
  worker: { format: 'es' },
  server: { headers: isolation },
  preview: { headers: isolation },
});
