import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { describe, expect, it } from 'vitest';
import { FacePolicyError } from '../../src/core/errors';
import { validateManifest, type Manifest } from '../../src/core/manifest';
import { checkModelPath, modelPathProblem } from '../../src/core/model-paths';
import { loadModel } from '../../src/player/model-loader';
import { checkModelFolder, resolveModelFile } from '../../src/player/model-paths';
import { checkGltfUris } from '../../src/face/gltf-uris';
import { MODEL_DIR, readBuffer } from './golden';

const BASE = 'http://localhost/models/default/';
const raw = () => JSON.parse(readFileSync(resolve(MODEL_DIR, 'manifest.json'), 'utf8')) as Manifest;

const hostile: [string, unknown, RegExp][] = [
  ['parent directory', '../secret.onnx', /climbs out of the model folder \(\.\.\)/],
  ['parent directory deeper', 'golden/../../x.onnx', /climbs out of the model folder/],
  ['percent-encoded ..', '%2e%2e/secret.onnx', /climbs out of the model folder \(\.\.\) \(decoded: "\.\.\/secret\.onnx"\)/],
  ['upper-case percent-encoded ..', '%2E%2E/secret.onnx', /climbs out/],
  ['percent-encoded slash', '..%2fsecret.onnx', /climbs out/],
  ['double-encoded ..', '%252e%252e/secret.onnx', /climbs out/],
  ['malformed escape', '%E0%A4%A.onnx', /malformed percent escape/],
  ['absolute URL', 'https://evil.example/denoiser.onnx', /is a URL with a scheme \(https:\)/],
  ['protocol-relative URL', '//evil.example/denoiser.onnx', /protocol-relative URL \(\/\/host\)/],
  ['absolute path', '/etc/passwd', /is an absolute path/],
  ['backslashes (UNC)', '\\\\host\\share\\x.onnx', /holds a backslash/],
  ['backslash ..', '..\\x.onnx', /holds a backslash/],
  ['encoded backslash', '%5c%5chost/x.onnx', /holds a backslash/],
  ['data: URL', 'data:application/octet-stream;base64,AAAA', /scheme \(data:\)/],
  ['blob: URL', 'blob:http://localhost/1234', /scheme \(blob:\)/],
  ['javascript: URL', 'javascript:alert(1)', /scheme \(javascript:\)/],
  ['drive letter', 'C:/x.onnx', /scheme \(C:\)/],
  ['query', 'denoiser.onnx?x=1', /query or fragment/],
  ['empty segment', 'golden//x.bin', /empty or "\." path segment/],
  ['dot segment', './denoiser.onnx', /empty or "\." path segment/],
  ['control character', 'deno\u0000iser.onnx', /control character/],
  ['empty', '', /is empty/],
  ['not a string', 42, /is not a string/],
];

describe('model folder paths', () => {
  it.each(['denoiser.onnx', 'golden/index.json', 'golden/denoiser_noise.bin', 'a b.onnx', 'v1.2/x.onnx'])('accepts %s', (p) => {
    expect(modelPathProblem(p)).toBeUndefined();
    expect(resolveModelFile(BASE, 'graphs.denoiser.file', p)).toBe(new URL(p, BASE).href);
  });

  it.each(hostile)('refuses a %s with the field and value named', (_what, value, why) => {
    const e = (() => { try { checkModelPath('graphs.denoiser.file', value, `${BASE}manifest.json`); } catch (x) { return x as FacePolicyError; } })();
    expect(e).toBeInstanceOf(FacePolicyError);
    expect(e!.code).toBe('manifest-invalid');
    expect(e!.message).toContain(`${BASE}manifest.json: graphs.denoiser.file is ${JSON.stringify(value)}, which `);
    expect(e!.message).toMatch(why);
    expect(e!.message).toMatch(/must be plain relative paths inside the folder/);
  });

  it.each(hostile)('validateManifest refuses a %s as template.file, graphs.*.file, golden.file and a files key', (_what, value, why) => {
    for (const mutate of [
      (m: Manifest) => { m.template.file = value as string; },
      (m: Manifest) => { m.graphs.perception.file = value as string; },
      (m: Manifest) => { m.golden = { file: value as string }; },
      // (an object key is always a string)
      ...(typeof value === 'string' ? [(m: Manifest) => { m.files[value] = 'a'.repeat(64); }] : []),
    ]) {
      const m = raw();
      mutate(m);
      const e = (() => { try { validateManifest(m, 'models/x/manifest.json'); } catch (x) { return x as FacePolicyError; } })();
      expect(e?.code).toBe('manifest-invalid');
      expect(e!.message).toMatch(/(template\.file|graphs\.perception\.file|golden\.file|files key) is /);
      expect(e!.message).toMatch(why);
    }
  });
});

describe('the model folder itself', () => {
  const page = 'http://localhost:4173/index.html';
  it('same origin loads', () => expect(() => checkModelFolder('http://localhost:4173/models/default/', page, false)).not.toThrow());
  it('another origin is refused unless the page opts in', () => {
    expect(() => checkModelFolder('https://cdn.example/models/default/', page, false))
      .toThrow(/The model folder https:\/\/cdn\.example\/models\/default\/ is on another origin \(https:\/\/cdn\.example\) than this page \(http:\/\/localhost:4173\)\. .*allowCrossOrigin option \(the allow-cross-origin attribute/);
    expect(() => checkModelFolder('https://cdn.example/models/default/', page, true)).not.toThrow();
  });
  it.each(['data:text/plain,x/', 'blob:http://localhost:4173/abc/', 'javascript:alert(1)//'])('a %s model folder is refused', (base) => {
    expect(() => checkModelFolder(base, page, true)).toThrow(/must be served over http or https/);
  });
});

/** fetch() over the model folder on disk, recording every URL asked for. */
function diskFetch(seen: string[], patch?: (m: Manifest) => void, tamper?: string): typeof fetch {
  return (async (input: RequestInfo | URL) => {
    const url = new URL(String(input));
    seen.push(url.href);
    const rel = decodeURIComponent(url.pathname).replace(/^\/models\/default\//, '');
    if (rel === 'manifest.json' && patch) {
      const m = raw();
      patch(m);
      return new Response(JSON.stringify(m));
    }
    try {
      const buf = new Uint8Array(readBuffer(resolve(MODEL_DIR, rel)));
      if (rel === tamper) buf[buf.length - 1] ^= 1;
      return new Response(buf, { headers: { 'Content-Length': String(buf.length) } });
    } catch {
      return new Response('not found', { status: 404 });
    }
  }) as typeof fetch;
}

describe('loading a hostile model folder', () => {
  it.each([
    ['%2e%2e/%2e%2e/package.json', /graphs\.denoiser\.file is "%2e%2e\/%2e%2e\/package\.json", which climbs out/],
    ['https://evil.example/denoiser.onnx', /graphs\.denoiser\.file is "https:\/\/evil\.example\/denoiser\.onnx", which is a URL with a scheme/],
  ])('refuses graphs.denoiser.file = %s before fetching anything but the manifest', async (file, why) => {
    const seen: string[] = [];
    const err = await loadModel(BASE, undefined, diskFetch(seen, (m) => {
      m.files[file] = m.files[m.graphs.denoiser.file];
      m.graphs.denoiser.file = file;
    })).catch((e) => e);
    expect(err.code).toBe('manifest-invalid');
    expect(err.message).toMatch(why);
    expect(seen).toEqual([`${BASE}manifest.json`]);
  });

  it('requires the template\'s sha256', async () => {
    const err = await loadModel(BASE, undefined, diskFetch([], (m) => {
      delete m.template.sha256;
      delete m.files[m.template.file];
    })).catch((e) => e);
    expect(err.code).toBe('manifest-invalid');
    expect(err.message).toMatch(/the template template\.glb has no sha256 \(template\.sha256 or files\["template\.glb"\]\)/);
  });

  it('checks a template listed only in template.sha256 (left out of files)', async () => {
    const err = await loadModel(BASE, undefined, diskFetch([], (m) => { delete m.files[m.template.file]; }, 'template.glb')).catch((e) => e);
    expect(err.code).toBe('hash-mismatch');
    expect(err.message).toMatch(/template\.glb failed its integrity check/);
  });
});

describe('the template\'s own resources', () => {
  /** A .glb whose JSON chunk is `json` (no binary chunk). */
  const glb = (json: object) => {
    const text = new TextEncoder().encode(JSON.stringify(json).padEnd(Math.ceil(JSON.stringify(json).length / 4) * 4, ' '));
    const b = new Uint8Array(20 + text.length);
    const v = new DataView(b.buffer);
    b.set([0x67, 0x6c, 0x54, 0x46]); v.setUint32(4, 2, true); v.setUint32(8, b.length, true);
    v.setUint32(12, text.length, true); v.setUint32(16, 0x4e4f534a, true); b.set(text, 20);
    return b.buffer;
  };
  const url = `${BASE}template.glb`;

  it('the shipped template (everything embedded) passes', () => {
    expect(() => checkGltfUris(readBuffer(resolve(MODEL_DIR, 'template.glb')), url)).not.toThrow();
  });

  it('embedded and in-folder resources pass', () => {
    expect(() => checkGltfUris(glb({ buffers: [{ byteLength: 4, uri: 'data:application/octet-stream;base64,AAAAAA==' }], images: [{ uri: 'textures/skin.png' }, { bufferView: 0 }] }), url)).not.toThrow();
  });

  it.each([
    ['images', 'https://evil.example/skin.png', /scheme \(https:\)/],
    ['images', '../../secret.png', /climbs out of the model folder/],
    ['buffers', '//evil.example/head.bin', /protocol-relative/],
    ['buffers', 'blob:http://localhost/1', /scheme \(blob:\)/],
  ])('a template whose %s uri is %s is refused, naming it', (kind, uri, why) => {
    const e = (() => { try { checkGltfUris(glb({ [kind]: [{ uri }] }), url); } catch (x) { return x as FacePolicyError; } })();
    expect(e?.code).toBe('template-invalid');
    expect(e!.message).toContain(`The template ${url} refers to ${kind}[0].uri ${JSON.stringify(uri)}, which `);
    expect(e!.message).toMatch(why);
  });
});
