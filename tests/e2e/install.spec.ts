import { expect, test, type Page } from '@playwright/test';
import { createHash } from 'node:crypto';
import { copyFileSync, mkdirSync, mkdtempSync, readdirSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import type { Server } from 'node:http';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
// @ts-expect-error plain JavaScript module without declarations
import { CSP, serve } from '../../examples/serve.mjs';
// @ts-expect-error plain JavaScript module without declarations
import { serveImportMapPages } from '../../examples/cdn-page/serve.mjs';
import { FIXTURES, fixture } from './helpers';
import { buildViteApp, installViteApp, packLibrary, type Packed } from './install/pack';

// The library as a user installs it: `npm pack` of this repository (one pack per run), installed
// offline into a fresh copy of examples/vite-app and built with Vite, and the same package's
// files behind the import-map pages (examples/cdn-page, examples/second-avatar). Every page is
// served with the strict Content-Security-Policy and cross-origin isolation.
test.describe.configure({ mode: 'serial' });

let work = '';
let packed: Packed;
let app = '';
const servers: Server[] = [];

test.beforeAll(async () => {
  test.setTimeout(300_000);
  work = mkdtempSync(join(tmpdir(), 'facepolicy-install-'));
  packed = packLibrary(work);
  console.log(`packed ${packed.tarball}: ${(packed.size / 1e6).toFixed(1)} MB (${(packed.unpackedSize / 1e6).toFixed(1)} MB unpacked, ${packed.files.length} files)`);
  app = installViteApp(work, packed.tarball);
});

test.afterAll(() => {
  for (const s of servers) s.close();
  if (work) rmSync(work, { recursive: true, force: true });
});

test.use({ viewport: { width: 900, height: 520 } });

test('the tarball holds the library, its types and runtime files, and nothing huge', () => {
  const paths = packed.files.map((f) => f.path);
  for (const f of ['package.json', 'CHANGELOG.md', 'docs/install.md', 'dist-lib/index.js', 'dist-lib/define-element.js', 'dist-lib/facepolicy.js',
    'dist-lib/types/src/lib.d.ts', 'dist-lib/types/src/element.d.ts', 'dist-lib/ort/ort-wasm-simd-threaded.wasm', 'dist-lib/ort/ort-wasm-simd-threaded.mjs',
    'dist-lib/basis/basis_transcoder.wasm']) expect(paths, f).toContain(f);
  expect(paths.some((p) => /^dist-lib\/assets\/inference\.worker-.*\.js$/.test(p)), 'the inference worker').toBe(true);
  expect(paths.some((p) => /^dist-lib\/assets\/capture\.worklet-.*\.js$/.test(p)), 'the capture worklet').toBe(true);
  // No model, corpus, checkpoint, training code or test data: the model is served by the page.
  expect(paths.filter((p) => /\.(onnx|pt|ckpt|npy|npz|glb|wav)$/.test(p) || /^(models|data|runs|training|tests|src)\//.test(p))).toEqual([]);
  expect(packed.size).toBeLessThan(20e6);

  const pkg = JSON.parse(readFileSync(join(app, 'node_modules/facepolicy/package.json'), 'utf8'));
  expect(pkg.private).toBeUndefined();
  expect(pkg.version).toMatch(/^\d+\.\d+\.\d+(-[\w.]+)?$/);
  expect(pkg.peerDependencies.three).toBeDefined();
  expect(pkg.dependencies?.three).toBeUndefined();
  expect(pkg.exports['.'].types).toBe('./dist-lib/types/src/lib.d.ts');
  // The library module leaves three.js to the page: bare imports of three and its add-ons only.
  const lib = readFileSync(join(app, 'node_modules/facepolicy/dist-lib/index.js'), 'utf8');
  expect(lib).not.toContain('Multiple instances of Three.js');
  const threeImports = [...lib.matchAll(/from\s*["'](three[^"']*)["']/g)].map((m) => m[1]);
  expect(threeImports).toContain('three');
  expect(threeImports.filter((s) => s !== 'three' && !s.startsWith('three/addons/'))).toEqual([]);
});

/** What a page did: console lines, page errors and CSP violations, from the first script on. */
async function watch(page: Page): Promise<{ console: string[]; errors: string[] }> {
  const seen = { console: [] as string[], errors: [] as string[] };
  await page.addInitScript(() => {
    (window as any).__csp = [];
    document.addEventListener('securitypolicyviolation', (e) => (window as any).__csp.push(`${e.violatedDirective} ${e.blockedURI}`));
  });
  page.on('console', (m) => seen.console.push(`${m.type()}: ${m.text()}`));
  page.on('pageerror', (e) => seen.errors.push(e.message));
  return seen;
}

/** Chooses the speech file in the page's file input, as a user does, and waits for the end of it. */
async function playSpeech(page: Page): Promise<Record<string, string>> {
  await expect(page.locator('#status')).toContainText('ready', { timeout: 90_000 });
  await page.setInputFiles('#audio', fixture('speech_22k.wav'));
  await page.waitForFunction(() => document.getElementById('status')!.dataset.ended, null, { timeout: 90_000 });
  return page.evaluate(() => ({ ...document.getElementById('status')!.dataset }) as Record<string, string>);
}

/** The face animated the file, and the page has one three.js and broke no rule. */
async function expectOneThreeAndAnimation(page: Page, seen: { console: string[]; errors: string[] }, status: Record<string, string>) {
  expect(status.ended).toBe('ended');
  expect(Number(status.frames)).toBeGreaterThan(100); // 5.7 s at 30 fps, every frame fired
  expect(Number(status.movedMm)).toBeGreaterThan(1);
  expect(seen.console.filter((l) => /Multiple instances of Three\.js/i.test(l))).toEqual([]);
  // three.js registers its revision once; a second copy would have warned above.
  const revision = JSON.parse(readFileSync(join(app, 'node_modules/three/package.json'), 'utf8')).version.split('.')[1];
  expect(await page.evaluate(() => (window as any).__THREE__)).toBe(revision);
  expect(seen.errors).toEqual([]);
  expect(seen.console.filter((l) => /Content Security Policy/i.test(l))).toEqual([]);
  expect(await page.evaluate(() => (window as any).__csp)).toEqual([]);
}

test('the tarball installed into a fresh Vite app: it builds, and the face animates a speech file', async ({ page }) => {
  test.setTimeout(180_000);
  const { dist, output } = buildViteApp(app);
  // The library adds no warning to the app's build (onnxruntime-web's self-URL stays opaque to Vite).
  expect(output).not.toContain("doesn't exist at build time");
  // The app's bundle holds three.js once (its own import and the library's are the same module).
  const js = readdirSync(join(dist, 'assets')).filter((f) => f.endsWith('.js')).map((f) => readFileSync(join(dist, 'assets', f), 'utf8')).join('\n');
  expect(js.split('Multiple instances of Three.js').length - 1).toBe(1);
  // The model folder is served beside the app at /models/default/ (the repository's, as a page would copy it).
  const { server, url } = await serve({ port: 0, isolate: true, mounts: { '/fixtures/': FIXTURES, '/': dist } });
  servers.push(server);
  const seen = await watch(page);
  await page.goto(`${url}/`);
  const status = await playSpeech(page);
  await expectOneThreeAndAnimation(page, seen, status);
  expect(await page.evaluate(() => crossOriginIsolated)).toBe(true);
});

let importMapUrl = '';
async function importMapServer(): Promise<string> {
  if (importMapUrl) return importMapUrl;
  // The installed package's files stand for the CDN's copy; three.js is the app's.
  const pkg = join(app, 'node_modules');
  const { server, url } = await serveImportMapPages({ port: 0, mounts: { '/dist-lib/': join(pkg, 'facepolicy/dist-lib'), '/three/': join(pkg, 'three'), '/fixtures/': FIXTURES } });
  servers.push(server);
  return (importMapUrl = url);
}

test('the CDN build through an import map: one module file, the page\'s three.js, a strict CSP', async ({ page }) => {
  const url = await importMapServer();
  const seen = await watch(page);
  const scripts: string[] = [];
  page.on('request', (r) => { if (r.resourceType() === 'script' && r.frame() === page.mainFrame()) scripts.push(new URL(r.url()).pathname); });
  await page.goto(`${url}/examples/cdn-page/`);
  const status = await playSpeech(page);
  await expectOneThreeAndAnimation(page, seen, status);
  // The page's thread loaded the library as one file (the worker and its onnxruntime-web are files
  // of their own, under assets/ and ort/); three.js and its add-ons came from the page's copy.
  expect(scripts.filter((p) => p.startsWith('/dist-lib/') && !/^\/dist-lib\/(assets|ort)\//.test(p))).toEqual(['/dist-lib/index.js']);
  expect(scripts).toContain('/three/build/three.module.js');
});

test('the CDN build from another origin: the worker starts from the page\'s origin, the files come from the CDN', async ({ page }) => {
  test.setTimeout(180_000);
  // The "CDN": the installed package's files and three.js on another origin, with CORS headers.
  const pkg = join(app, 'node_modules');
  const cdn = await serve({ port: 0, isolate: false, cors: true, mounts: { '/facepolicy/': join(pkg, 'facepolicy/dist-lib'), '/three/': join(pkg, 'three') } });
  servers.push(cdn.server);
  // The page: examples/cdn-page with its import map naming the CDN's URLs, and the policy a page
  // needs for that: the CDN in script-src, connect-src and worker-src (a module worker's imports
  // are worker requests), and blob: workers (the worker's start).
  const dir = join(work, 'cross-origin-page');
  mkdirSync(dir, { recursive: true });
  for (const f of ['main.js', 'style.css']) copyFileSync(join(import.meta.dirname, '../../examples/cdn-page', f), join(dir, f));
  const map = JSON.stringify({ imports: { three: `${cdn.url}/three/build/three.module.js`, 'three/addons/': `${cdn.url}/three/examples/jsm/`, facepolicy: `${cdn.url}/facepolicy/index.js` } });
  const html = readFileSync(join(import.meta.dirname, '../../examples/cdn-page/index.html'), 'utf8').replace(/(<script type="importmap">)[\s\S]*?(<\/script>)/, `$1${map}$2`);
  writeFileSync(join(dir, 'index.html'), html);
  const hash = createHash('sha256').update(map).digest('base64');
  const csp = `${CSP.replace("script-src 'self'", `script-src 'self' ${cdn.url} 'sha256-${hash}'`)}; connect-src 'self' ${cdn.url}; worker-src 'self' blob: ${cdn.url}`;
  const site = await serve({ port: 0, isolate: true, csp, mounts: { '/page/': dir, '/fixtures/': FIXTURES } });
  servers.push(site.server);
  const seen = await watch(page);
  const fromCdn: string[] = [];
  page.on('request', (r) => { if (r.url().startsWith(cdn.url)) fromCdn.push(new URL(r.url()).pathname); });
  await page.goto(`${site.url}/page/`);
  const status = await playSpeech(page);
  await expectOneThreeAndAnimation(page, seen, status);
  // The worker ran the CDN's file, and onnxruntime's wasm came from the CDN too.
  expect(page.workers().some((w) => w.url().startsWith('blob:'))).toBe(true);
  expect(fromCdn.some((p) => /^\/facepolicy\/assets\/inference\.worker-.*\.js$/.test(p))).toBe(true);
  expect(fromCdn.some((p) => p.startsWith('/facepolicy/ort/') && p.endsWith('.wasm'))).toBe(true);
});

test('the second avatar: the ARKit weights pose a head the page builds and draws', async ({ page }) => {
  const url = await importMapServer();
  const seen = await watch(page);
  await page.goto(`${url}/examples/second-avatar/`);
  const head = await page.evaluate(() => {
    const h = (window as any).secondHead;
    let vertices = 0;
    h.group.traverse((o: any) => { if (o.isMesh) vertices += o.geometry.getAttribute('position').count; });
    return { names: h.names.length, vertices };
  });
  expect(head.names).toBe(52);
  expect(head.vertices).toBeGreaterThan(1000);
  // Record the page's head pose while the file plays: its jaw follows the face's.
  await page.evaluate(() => {
    const w = window as any;
    w.__poses = [];
    document.querySelector('face-policy')!.addEventListener('frame', (e: any) => {
      const lips = w.secondHead.group.children.find((m: any) => m.morphTargetDictionary?.mouthSmile_L !== undefined && m.morphTargetDictionary?.mouthPucker !== undefined);
      w.__poses.push({ face: e.detail.arkitWeights[24], head: lips.morphTargetInfluences[lips.morphTargetDictionary.jawOpen] });
    });
  });
  const status = await playSpeech(page);
  expect(status.ended).toBe('ended');
  expect(Number(status.maxJaw)).toBeGreaterThan(0.05);
  const poses: { face: number; head: number }[] = await page.evaluate(() => (window as any).__poses);
  expect(poses.length).toBeGreaterThan(100);
  for (const p of poses) expect(p.head).toBeCloseTo(p.face, 6);
  expect(seen.errors).toEqual([]);
  expect(seen.console.filter((l) => /Multiple instances of Three\.js|Content Security Policy/i.test(l))).toEqual([]);
  expect(await page.evaluate(() => (window as any).__csp)).toEqual([]);
  await page.screenshot({ path: test.info().outputPath('second-avatar.png') });
});
