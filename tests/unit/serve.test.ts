import { request } from 'node:http';
import { afterAll, beforeAll, describe, expect, it } from 'vitest';
// @ts-expect-error plain JavaScript module without declarations
import { serve } from '../../examples/serve.mjs';

// The strict-CSP example server that the embedding docs point to: a hostile URL must not take it down.
let server: { close: () => void };
let base: string;

beforeAll(async () => {
  const started = await serve({ port: 0 });
  server = started.server;
  base = started.url;
});
afterAll(() => server.close());

/** Raw GET, so that malformed escapes reach the server exactly as written. */
function get(path: string): Promise<{ status: number; body: string }> {
  return new Promise((ok, fail) => {
    const req = request(`${base}${path}`, (res) => {
      let body = '';
      res.on('data', (chunk) => (body += chunk));
      res.on('end', () => ok({ status: res.statusCode ?? 0, body }));
    });
    req.on('error', fail);
    req.end();
  });
}

describe('examples/serve.mjs', () => {
  it('answers a malformed percent-escape with 400 and keeps serving', async () => {
    for (const bad of ['/examples/%E0%A4%A', '/models/%', '/%ZZ']) {
      const res = await get(bad);
      expect(res.status).toBe(400);
      expect(res.body).toMatch(/malformed percent-escape/);
    }
    const ok = await get('/models/default/manifest.json');
    expect(ok.status).toBe(200);
    expect(JSON.parse(ok.body).name).toBe('default');
  });

  it('refuses paths that climb out of a served folder', async () => {
    for (const escape of ['/models/%2e%2e/package.json', '/models/..%2fpackage.json', '/examples/../package.json']) {
      expect((await get(escape)).status).toBe(404);
    }
  });
});
