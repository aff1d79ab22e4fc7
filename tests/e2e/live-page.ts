import { execFileSync } from 'node:child_process';
import { mkdtempSync, writeFileSync } from 'node:fs';
import type { Server } from 'node:http';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';
import type { Page } from '@playwright/test';
// @ts-expect-error plain JavaScript module without declarations
import { serve } from '../../examples/serve.mjs';
import { FIXTURES } from './helpers';

/**
 * The library as a page uses it (dist-lib/ built here), served by examples/serve.mjs with its
 * strict Content-Security-Policy, on an empty page of its own: the live-audio tests drive one
 * face through the JS API. Not cross-origin isolated (single-threaded WASM: the least CPU).
 */
export async function startLibraryServer(): Promise<{ server: Server; url: string }> {
  execFileSync('npm', ['run', '--silent', 'build:lib'], { cwd: resolve(import.meta.dirname, '../..'), stdio: 'inherit' });
  const blank = mkdtempSync(join(tmpdir(), 'facepolicy-live-'));
  writeFileSync(join(blank, 'index.html'), '<!doctype html><html lang="en"><head><meta charset="utf-8"><title>live audio</title></head><body></body></html>\n');
  return serve({ port: 0, isolate: false, mounts: { '/fixtures/': FIXTURES, '/blank/': blank } });
}

/**
 * Opens the blank page and makes one face there (`window.face`, a FacePlayer from createFace),
 * loaded, with counters a test reads in `window.live`: `errors` (every `error` event),
 * `contexts` (AudioContexts made by the page and not closed), and the inference worker's streams
 * as the page's messages show them (`workerStarts`, `workerStops`, `workerDone`).
 */
export async function openFace(page: Page, base: string, options: Record<string, unknown> = {}): Promise<void> {
  await page.addInitScript(() => {
    const live = { errors: [] as string[], contexts: 0, workerStarts: 0, workerStops: 0, workerDone: 0 };
    (window as any).live = live;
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
