/**
 * The library build (npm run build:lib → dist-lib/): ES modules for the custom element and the JS
 * API, with three.js and onnxruntime-web bundled in, the inference worker as its own file, and
 * the runtime files the page fetches at run time copied beside them:
 *
 *   dist-lib/facepolicy.js        the API (createFace, FacePolicyElement, defineFacePolicyElement, …)
 *   dist-lib/element.js           side effect only: registers <face-policy>
 *   dist-lib/*.js, assets/*.js    shared chunks, the inference worker and its onnxruntime-web build
 *   dist-lib/ort/                 onnxruntime-web's .mjs/.wasm (WASM, and WebGPU's asyncify build)
 *   dist-lib/basis/               the KTX2 transcoder three.js loads for compressed templates
 *   dist-lib/types/               type declarations (tsc -p tsconfig.lib.json)
 *
 * The page finds ort/ and basis/ next to the library module unless the `assets` option moves them.
 */
import { cpSync, mkdirSync } from 'node:fs';
import { resolve } from 'node:path';
import { defineConfig, defaultClientConditions, type Plugin } from 'vite';

const root = import.meta.dirname;
const outDir = resolve(root, 'dist-lib');
const ortDist = resolve(root, 'node_modules/onnxruntime-web/dist');

/** Files fetched by URL at run time, so they cannot go through the bundler. */
const runtimeFiles: { from: string; to: string }[] = [
  ...['ort-wasm-simd-threaded.mjs', 'ort-wasm-simd-threaded.wasm', 'ort-wasm-simd-threaded.asyncify.mjs', 'ort-wasm-simd-threaded.asyncify.wasm']
    .map((f) => ({ from: resolve(ortDist, f), to: `ort/${f}` })),
  ...['basis_transcoder.js', 'basis_transcoder.wasm']
    .map((f) => ({ from: resolve(root, 'node_modules/three/examples/jsm/libs/basis', f), to: `basis/${f}` })),
];

function copyRuntimeFiles(): Plugin {
  return {
    name: 'facepolicy-runtime-files',
    closeBundle() {
      for (const { from, to } of runtimeFiles) {
        const target = resolve(outDir, to);
        mkdirSync(resolve(target, '..'), { recursive: true });
        cpSync(from, target);
      }
    },
  };
}

/**
 * KTX2Loader's default transcoder URLs (new URL('../libs/basis/…', import.meta.url)) would be inlined
 * as 700 KB of base64 by a library build; the face always sets the transcoder path to basis/.
 */
function dropKtx2DefaultTranscoder(): Plugin {
  return {
    name: 'facepolicy-drop-ktx2-default-transcoder',
    enforce: 'pre',
    transform(code, id) {
      if (!id.endsWith('KTX2Loader.js')) return;
      const out = code.replace(/new URL\(\s*'\.\.\/libs\/basis\/basis_transcoder\.(wasm|js)',\s*import\.meta\.url\s*\)\.toString\(\)/g, "''");
      if (out === code) this.error('KTX2Loader no longer has the default transcoder URLs this build removes: check the three.js update');
      return { code: out, map: null };
    },
  };
}

/**
 * three.js registers itself as window.__THREE__; the library bundles its own copy and leaves the
 * page's globals alone (the "multiple instances" warning for a page with its own three.js stays).
 */
function noThreeGlobal(): Plugin {
  return {
    name: 'facepolicy-no-three-global',
    enforce: 'pre',
    transform(code, id) {
      if (!id.endsWith('three.core.js')) return;
      const out = code.replace('window.__THREE__ = REVISION;', '');
      if (out === code) this.error('three.core.js no longer sets window.__THREE__ as this build expects: check the three.js update');
      return { code: out, map: null };
    },
  };
}

export default defineConfig({
  // Relative URLs (new URL(..., import.meta.url)) for the worker and the worklet: the library works
  // wherever it is served from, and bundlers that read it (Vite, webpack 5) pick the files up.
  base: './',
  publicDir: false,
  resolve: {
    // onnxruntime-web's build without its .mjs glue inlined: the glue and the .wasm are fetched from
    // ort/ (the configurable assets URL) instead of hashed copies inside the bundle.
    conditions: ['onnxruntime-web-use-extern-wasm', ...defaultClientConditions],
  },
  worker: { format: 'es' },
  plugins: [dropKtx2DefaultTranscoder(), noThreeGlobal(), copyRuntimeFiles()],
  build: {
    outDir,
    emptyOutDir: true,
    target: 'es2022',
    chunkSizeWarningLimit: 2048,
    minify: true,
    lib: {
      entry: { facepolicy: resolve(root, 'src/lib.ts'), element: resolve(root, 'src/element.ts') },
      formats: ['es'],
    },
    rolldownOptions: {
      // The worker bundle is slow on a busy machine; that is not worth a warning in every test run.
      checks: { bundlerTimings: false },
      // Every main-thread chunk in the root folder: the default assets URL is "next to the module".
      output: { entryFileNames: '[name].js', chunkFileNames: 'facepolicy-[hash].js' },
    },
  },
});
