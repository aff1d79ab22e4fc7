import { expect, test } from '@playwright/test';
import { hook, waitReady } from './helpers';

// Default launch: no --enable-unsafe-webgpu, so Chromium has no WebGPU adapter and the app must
// fall back to WASM by itself.

test('without WebGPU the app falls back to WASM, says so, and renders the face', async ({ page }) => {
  await page.goto('/');
  await waitReady(page);
  const h = await hook(page);
  expect(h.backend?.backend).toBe('wasm');
  expect(h.backend?.fallbackReason).toMatch(/WebGPU/);
  expect(h.vertexCount).toBeGreaterThan(1000);
  await expect(page.locator('#backend')).toHaveText(/^WASM · \d+ threads?$/);
  // Served cross-origin isolated, so WASM threads are possible.
  expect(await page.evaluate(() => crossOriginIsolated)).toBe(true);
  await expect(page.locator('#load-overlay')).toBeHidden();

  const shot = await page.locator('#face').screenshot({ path: test.info().outputPath('face.png') });
  await test.info().attach('face', { body: shot, contentType: 'image/png' });
  // A lit head, not an empty canvas: most of the centre differs clearly from the background.
  const fraction = await page.evaluate(async (png) => {
    const img = await createImageBitmap(new Blob([new Uint8Array(png)], { type: 'image/png' }));
    const g = new OffscreenCanvas(img.width, img.height).getContext('2d')!;
    g.drawImage(img, 0, 0);
    const bg = g.getImageData(2, 2, 1, 1).data;
    const { data } = g.getImageData(img.width * 0.35, img.height * 0.3, img.width * 0.3, img.height * 0.4);
    let differing = 0;
    for (let i = 0; i < data.length; i += 4) {
      if (Math.abs(data[i] - bg[0]) + Math.abs(data[i + 1] - bg[1]) + Math.abs(data[i + 2] - bg[2]) > 60) differing++;
    }
    return differing / (data.length / 4);
  }, [...shot]);
  expect(fraction).toBeGreaterThan(0.6);
});

test('the golden streaming run passes in the browser (WASM)', async ({ page }) => {
  await page.goto('/');
  await waitReady(page);
  const result = await page.evaluate(() => (window as any).__facepolicy.selfTest());
  expect(result.error).toBeUndefined();
  expect(result.backend.backend).toBe('wasm');
  expect(result.maxError).toBeLessThanOrEqual(result.tolerance);
  expect(result.passed).toBe(true);
});

test('a deformed head renders through the vertex path: the template\'s jawOpen pose opens the mouth', async ({ page }) => {
  // The same setVertices path the model drives, fed with the template's own jawOpen target:
  // positions, normals and the lower teeth must all follow.
  const mouth = async (url: string) => {
    await page.goto(url);
    await waitReady(page);
    const png = await page.locator('#face').screenshot({ path: test.info().outputPath(`${url.includes('pose') ? 'open' : 'rest'}.png`) });
    return { png, opening: (await hook(page)).mouthOpening };
  };
  const rest = await mouth('/');
  const open = await mouth('/?pose=jawOpen:0.6');
  await expect(page.locator('#message')).toHaveAttribute('data-code', 'pose');
  expect(open.opening).toBeGreaterThan(5e-3); // millimetres of opening, from the lip vertices
  // The lower part of the face changes visibly; the forehead does not.
  const diff = await page.evaluate(async ([a, b]) => {
    const load = async (png: number[]) => {
      const img = await createImageBitmap(new Blob([new Uint8Array(png)], { type: 'image/png' }));
      const g = new OffscreenCanvas(img.width, img.height).getContext('2d')!;
      g.drawImage(img, 0, 0);
      return g.getImageData(0, 0, img.width, img.height);
    };
    const [x, y] = [await load(a), await load(b)];
    const band = (from: number, to: number) => {
      let changed = 0, n = 0;
      for (let r = Math.floor(x.height * from); r < x.height * to; r++) {
        for (let c = Math.floor(x.width * 0.3); c < x.width * 0.7; c++, n++) {
          const i = (r * x.width + c) * 4;
          if (Math.abs(x.data[i] - y.data[i]) + Math.abs(x.data[i + 1] - y.data[i + 1]) + Math.abs(x.data[i + 2] - y.data[i + 2]) > 40) changed++;
        }
      }
      return changed / n;
    };
    return { forehead: band(0.2, 0.35), mouth: band(0.7, 0.9) };
  }, [[...rest.png], [...open.png]]);
  expect(diff.mouth).toBeGreaterThan(0.05);
  expect(diff.forehead).toBeLessThan(0.01);
});
