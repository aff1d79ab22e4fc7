/**
 * The library build (npm run build:lib → dist-lib/), two passes into one folder:
 *
 *   vite build -c vite.lib.config.ts                    the package: three.js from the page
 *   vite build -c vite.lib.config.ts --mode standalone  the same API with its own three.js inside
 *
 *   dist-lib/index.js             the package's module: the whole API in one ES module file; it
 *                                 imports `three` and `three/addons/…` (peer dependency), so an
 *                                 app's bundler or a page's import map gives it the page's copy.
 *                                 It is also the CDN build (docs/install.md)
 *   dist-lib/define-element.js    side effect only: registers <face-policy> (`facepolicy/element`)
 *   dist-lib/facepolicy.js,       the standalone build: three.js bundled in (without registering
 *     element.js,                 window.__THREE__), for pages with neither a bundler nor an import
 *     facepolicy-[hash].js        map (examples/two-faces)
 *   dist-lib/assets/              the inference worker with onnxruntime-web bundled in, the
 *                                 microphone's AudioWorklet (the same files for both builds)
 *   dist-lib/ort/                 onnxruntime-web's .mjs/.wasm (WASM, and WebGPU's asyncify build)
 *   dist-lib/basis/               the KTX2 transcoder three.js loads for compressed templates
 *   dist-lib/types/               type declarations (tsc -p tsconfig.lib.json)
 *
 * The page finds ort/ and basis/ next to the library module unless the `assets` option moves them
 * (an app bundler puts the library into its own chunks, so there it is set: docs/install.md).
 *
 * onnxruntime-web is bundled into the worker rather than left a dependency: its JS and the
 * .mjs/.wasm in ort/ must come from the same release (the glue and the binary are built together),
 * and bundling both here pins them together whatever onnxruntime-web version an app has itself.
 */
import { cpSync, mkdirSync } from 'node:fs';
import { resolve } from 'node:path';
import { defineConfig, defaultClientConditions, type Plugin, type UserConfig } from 'vite';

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
 * three.js stays the page's: `three` and its add-ons are left as imports. The add-ons are written
 * as `three/addons/…` (three's own export for examples/jsm/), the one prefix an import map needs.
 */
function threeFromThePage(): Plugin {
  return {
    name: 'facepolicy-three-external',
    enforce: 'pre',
    resolveId(id) {
      if (id === 'three' || id.startsWith('three/addons/')) return { id, external: true };
      if (id.startsWith('three/examples/jsm/')) return { id: `three/addons/${id.slice('three/examples/jsm/'.length)}`, external: true };
      if (id.startsWith('three/')) this.error(`${id}: only 'three' and 'three/addons/…' may be imported, the two names the page maps`);
      return null;
    },
  };
}

/** The one-line module behind `import 'facepolicy/element'`, so index.js stays the only code file. */
function defineElementModule(): Plugin {
  return {
    name: 'facepolicy-define-element',
    generateBundle() {
      this.emitFile({
        type: 'asset',
        fileName: 'define-element.js',
        source: "// Registers <face-policy>.\nimport { defineFacePolicyElement } from './index.js';\ndefineFacePolicyElement();\n",
      });
    },
  };
}

/**
 * onnxruntime-web finds its own file with `new (let e = URL)('ort.wasm.min.mjs', import.meta.url)`,
 * written so that bundlers leave it alone (the face sets ort/'s URL, so it is never fetched). The
 * minifier folds that back into `new URL('…', import.meta.url)`, which an app's bundler then tries
 * to resolve at build time and warns about; `new globalThis.URL` keeps it opaque to them.
 */
function ortSelfUrlOpaque(): Plugin {
  return {
    name: 'facepolicy-ort-self-url-opaque',
    // Before the chunks' hashes are computed, so that the file names follow the content.
    renderChunk(code) {
      const out = code.replace(/\bnew URL\((`|"|')(ort[\w.-]*\.mjs)\1,\s*import\.meta\.url\)/g, 'new globalThis.URL($1$2$1, import.meta.url)');
      return out === code ? null : { code: out, map: null };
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
 * three.js registers itself as window.__THREE__; the standalone build bundles its own copy and
 * leaves the page's globals alone (the "multiple instances" warning for a page with its own
 * three.js stays: such a page wants index.js).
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

function libraryConfig(standalone: boolean): UserConfig {
  return {
    // Relative URLs (new URL(..., import.meta.url)) for the worker and the worklet: the library works
    // wherever it is served from, and bundlers that read it (Vite, webpack 5) pick the files up.
    base: './',
    publicDir: false,
    resolve: {
      // onnxruntime-web's build without its .mjs glue inlined: the glue and the .wasm are fetched from
      // ort/ (the configurable assets URL) instead of hashed copies inside the bundle.
      conditions: ['onnxruntime-web-use-extern-wasm', ...defaultClientConditions],
    },
    worker: { format: 'es', plugins: () => [ortSelfUrlOpaque()] },
    plugins: standalone
      ? [dropKtx2DefaultTranscoder(), noThreeGlobal()]
      : [threeFromThePage(), defineElementModule(), copyRuntimeFiles()],
    build: {
      outDir,
      // The package pass runs first and starts from an empty folder; the standalone pass adds to it.
      emptyOutDir: !standalone,
      target: 'es2022',
      chunkSizeWarningLimit: 2048,
      minify: true,
      lib: {
        entry: standalone
          ? { facepolicy: resolve(root, 'src/lib.ts'), element: resolve(root, 'src/element.ts') }
          : { index: resolve(root, 'src/lib.ts') },
        formats: ['es'],
      },
      rolldownOptions: {
        // The worker bundle is slow on a busy machine; that is not worth a warning in every test run.
        checks: { bundlerTimings: false },
        // Every main-thread chunk in the root folder: the default assets URL is "next to the module".
        output: standalone
          ? { entryFileNames: '[name].js', chunkFileNames: 'facepolicy-[hash].js' }
          : { entryFileNames: '[name].js', codeSplitting: false },
      },
    },
  };
}

export default defineConfig(({ mode }) => libraryConfig(mode === 'standalone'));
