import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { FacePolicyError } from '../../src/core/errors';
import { fetchBinary, loadModel } from '../../src/player/model-loader';
import { MODEL_DIR, readBuffer } from './golden';

const BASE = 'http://localhost/models/default/';
const URL1 = `${BASE}denoiser.onnx`;
// Short clocks for the tests (the defaults: 20 s stall, 10 min per file, 2 retries).
const quick = { stallMs: 100, timeoutMs: 60_000, retryDelayMs: 1 };

/** A body that delivers `chunks` bytes and then stops sending (neither ends nor fails). */
function stalling(chunks: number, chunk = 1000): ReadableStream<Uint8Array> {
  let sent = 0;
  return new ReadableStream({
    pull(c) {
      if (sent++ < chunks) c.enqueue(new Uint8Array(chunk));
      else return new Promise(() => {}); // never
    },
  });
}

async function failure(p: Promise<unknown>): Promise<FacePolicyError> {
  const e = await p.then(() => undefined, (x) => x);
  expect(e).toBeInstanceOf(FacePolicyError);
  return e as FacePolicyError;
}

describe('download limits', () => {
  it('a download that stalls is retried, then fails naming the file, where it stopped and what to do', async () => {
    let calls = 0;
    const e = await failure(fetchBinary(URL1, (async () => { calls++; return new Response(stalling(3), { headers: { 'Content-Length': '22900000' } }); }) as typeof fetch, () => {}, quick));
    expect(e.code).toBe('download-stalled');
    expect(e.message).toBe(`The download of ${URL1} stalled: no bytes for 100 ms after 0.0 MB (tried 3 times). Check the connection and reload the page.`);
    expect(calls).toBe(3);
  });

  it('a server that never answers stalls too (no headers)', async () => {
    const e = await failure(fetchBinary(URL1, (() => new Promise(() => {})) as typeof fetch, () => {}, { ...quick, retries: 0 }));
    expect(e.code).toBe('download-stalled');
    expect(e.message).toMatch(/The download of http:\/\/localhost\/models\/default\/denoiser\.onnx stalled: no bytes for/);
  });

  it('a stall that recovers on the retry loads', async () => {
    let calls = 0;
    const body = new Uint8Array(5000).fill(7);
    const buf = await fetchBinary(URL1, (async () => (++calls === 1 ? new Response(stalling(2)) : new Response(body))) as typeof fetch, () => {}, quick);
    expect(new Uint8Array(buf)).toEqual(body);
    expect(calls).toBe(2);
  });

  it('a cut download names the file and how much arrived', async () => {
    const cut = () => new ReadableStream<Uint8Array>({
      start(c) { c.enqueue(new Uint8Array(2_000_000)); },
      pull(c) { c.error(new TypeError('network error')); },
    });
    const e = await failure(fetchBinary(URL1, (async () => new Response(cut(), { headers: { 'Content-Length': '8800000' } })) as typeof fetch, () => {}, quick));
    expect(e.code).toBe('model-load-failed');
    expect(e.message).toBe(`The download of ${URL1} was cut after 2.0 MB of 8.8 MB: network error (tried 3 times). Check the connection and reload the page.`);
  });

  it('a body shorter than its Content-Length names the file', async () => {
    const e = await failure(fetchBinary(URL1, (async () => new Response(new Uint8Array(10), { headers: { 'Content-Length': '20' } })) as typeof fetch, () => {}, { ...quick, retries: 0 }));
    expect(e.message).toMatch(/denoiser\.onnx arrived incomplete \(10 of 20 bytes\)/);
  });

  it('a 1.5 GB graph is refused from its Content-Length before a byte of it is read', async () => {
    let pulls = 0;
    const body = new ReadableStream<Uint8Array>({ pull(c) { pulls++; c.enqueue(new Uint8Array(1 << 20)); } }, { highWaterMark: 0 });
    const e = await failure(fetchBinary(URL1, (async () => new Response(body, { headers: { 'Content-Length': '1500000000' } })) as typeof fetch, () => {}));
    expect(e.code).toBe('file-too-large');
    expect(e.message).toBe(`${URL1} is 1500.0 MB, more than the 200.0 MB a model file may have here. It is not a model this app can run (or not a model file at all); re-export the model or check the server.`);
    expect(pulls).toBe(0);
  });

  it('a graph without Content-Length is aborted as soon as it passes the cap', async () => {
    let pulls = 0;
    const chunk = new Uint8Array(1 << 20); // the same megabyte again and again: nothing is kept here
    const body = new ReadableStream<Uint8Array>({ pull(c) { pulls++; c.enqueue(chunk); } }, { highWaterMark: 0 });
    const e = await failure(fetchBinary(URL1, (async () => new Response(body)) as typeof fetch, () => {}));
    expect(e.code).toBe('file-too-large');
    expect(e.message).toMatch(/denoiser\.onnx is over 199\.2 MB and still arriving, more than the 200\.0 MB a model file may have here/);
    expect(pulls).toBeLessThan(200e6 / (1 << 20) + 4); // stopped at the cap, not at 1.5 GB
  });

  it('a 404 is not retried and says to check the folder', async () => {
    let calls = 0;
    const e = await failure(fetchBinary(URL1, (async () => { calls++; return new Response('x', { status: 404, statusText: 'Not Found' }); }) as typeof fetch, () => {}, quick));
    expect(calls).toBe(1);
    expect(e.message).toBe(`Could not fetch ${URL1}: HTTP 404 Not Found. Check that the model folder exists and was exported completely.`);
  });

  it('one failing file stops the model load with its own error', async () => {
    const e = await failure(loadModel(BASE, undefined, (async (input: RequestInfo | URL) => {
      const rel = new URL(String(input)).pathname.replace(/^\/models\/default\//, '');
      if (rel === 'denoiser.onnx') return new Response(stalling(1));
      return new Response(new Uint8Array(readBuffer(resolve(MODEL_DIR, rel))));
    }) as typeof fetch, { limits: { ...quick, retries: 1 } }));
    expect(e.code).toBe('download-stalled');
    expect(e.message).toMatch(/The download of http:\/\/localhost\/models\/default\/denoiser\.onnx stalled: .* \(tried 2 times\)/);
  });

  it('the default model still loads with the default limits', async () => {
    const model = await loadModel(BASE, undefined, (async (input: RequestInfo | URL) => {
      const rel = new URL(String(input)).pathname.replace(/^\/models\/default\//, '');
      const buf = rel === 'manifest.json' ? readFileSync(resolve(MODEL_DIR, rel)) : new Uint8Array(readBuffer(resolve(MODEL_DIR, rel)));
      return new Response(buf, { headers: { 'Content-Length': String(buf.length) } });
    }) as typeof fetch);
    expect(model.graphs.denoiser.byteLength).toBeGreaterThan(1e6);
  });
});
