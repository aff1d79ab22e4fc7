import { execFileSync } from 'node:child_process';
import { cpSync, existsSync, mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import type { Server } from 'node:http';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import type { Page } from '@playwright/test';
// @ts-expect-error plain JavaScript module without declarations
import { serve } from '../../examples/serve.mjs';
import { FIXTURES } from './helpers';

let built: string | undefined;

/**
 * The library as a page uses it (dist-lib/ built here), served by examples/serve.mjs with its
 * strict Content-Security-Policy (or `csp`), on an empty page of its own: the live-audio tests
 * drive one face through the JS API. Not cross-origin isolated (single-threaded WASM: the least CPU).
 * `mounts` adds folders of the test's own (a model it exported, say) beside the page and the library.
 */
export async function startLibraryServer(opts: { csp?: string; mounts?: Record<string, string> } = {}): Promise<{ server: Server; url: string }> {
  const root = resolve(import.meta.dirname, '../..');
  if (!built) {
    const dir = mkdtempSync(join(tmpdir(), 'facepolicy-live-'));
    process.on('exit', () => rmSync(dir, { recursive: true, force: true }));
    writeFileSync(join(dir, 'index.html'), '<!doctype html><html lang="en"><head><meta charset="utf-8"><title>live audio</title></head><body></body></html>\n');
    // A copy of the build, so that another build of dist-lib/ while this runs cannot pull it away
    // (and built again if one did while it was copied).
    const lib = join(dir, 'lib');
    for (let attempt = 1; ; attempt++) {
      rmSync(lib, { recursive: true, force: true });
      try {
        execFileSync('npm', ['run', '--silent', 'build:lib'], { cwd: root, stdio: 'inherit' });
        cpSync(resolve(root, 'dist-lib'), lib, { recursive: true });
        if (['facepolicy.js', 'ort/ort-wasm-simd-threaded.wasm'].every((f) => existsSync(join(lib, f)))) break;
      } catch (e) { if (attempt === 3) throw e; /* another build removed files meanwhile */ }
      if (attempt === 3) throw new Error('dist-lib/ kept changing while it was copied: is another build running?');
    }
    built = dir;
  }
  return serve({ port: 0, isolate: false, csp: opts.csp, mounts: { ...opts.mounts, '/fixtures/': FIXTURES, '/blank/': built, '/dist-lib/': join(built, 'lib') } });
}

/**
 * Opens the blank page and makes one face there (`window.face`, a FacePlayer from createFace),
 * loaded, with `window.loadPcm(url)` (a WAV's 16-bit samples) and counters a test reads in `window.live`: `errors` (every `error` event),
 * `contexts` (AudioContexts made by the page and not closed), and the inference worker's streams
 * as the page's messages show them (`workerStarts`, `workerStops`, `workerDone`).
 */
export async function openFace(page: Page, base: string, options: Record<string, unknown> = {}): Promise<void> {
  await page.addInitScript(() => {
    const live = { errors: [] as string[], contexts: 0, workerStarts: 0, workerStops: 0, workerDone: 0 };
    (window as any).live = live;
    // The 16-bit samples of a mono PCM WAV, straight from its data chunk.
    (window as any).loadPcm = async (url: string): Promise<Int16Array> => {
      const bytes = await (await fetch(url)).arrayBuffer();
      const view = new DataView(bytes);
      for (let o = 12; o + 8 <= bytes.byteLength;) {
        const id = String.fromCharCode(...new Uint8Array(bytes, o, 4)), size = view.getUint32(o + 4, true);
        if (id === 'data') return new Int16Array(bytes.slice(o + 8, o + 8 + size));
        o += 8 + size + (size & 1);
      }
      throw new Error(`${url}: no data chunk`);
    };
    const Native = window.AudioContext;
    (window as any).AudioContext = class extends Native {
      constructor(opts?: AudioContextOptions) {
        super(opts);
        live.contexts++;
        const close = this.close.bind(this);
        let closed = false;
        this.close = () => { if (!closed) { closed = true; live.contexts--; } return close(); };
      }
    };
    const NativeWorker = window.Worker;
    (window as any).Worker = class extends NativeWorker {
      private readonly inference: boolean;
      constructor(url: string | URL, opts?: WorkerOptions) {
        super(url, opts);
        this.inference = !!opts?.name?.startsWith('facepolicy-inference');
        if (this.inference) this.addEventListener('message', (e: MessageEvent) => { if (e.data?.type === 'done') live.workerDone++; });
      }
      override postMessage(msg: any, transfer?: any): void {
        if (this.inference && msg?.type === 'start') live.workerStarts++;
        if (this.inference && msg?.type === 'stop') live.workerStops++;
        super.postMessage(msg, transfer);
      }
    };
  });
  await page.goto(`${base}/blank/`);
  await page.evaluate(async (options) => {
    const lib = await import('/dist-lib/facepolicy.js' as string);
    const box = document.createElement('div');
    box.style.width = box.style.height = '240px';
    document.body.append(box);
    const face = lib.createFace(box, { model: '/models/default/', textures: 'plain', ...options });
    (window as any).face = face;
    (window as any).lib = lib;
    face.addEventListener('error', (e: any) => (window as any).live.errors.push(`${e.detail.code}: ${e.detail.message}`));
    await face.loaded();
  }, options);
}
