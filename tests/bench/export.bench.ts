import { readFileSync } from 'node:fs';
import { resolve } from 'node:path';
import { test, type Page } from '@playwright/test';
import { arkitResidual, createArkitSolver } from '../../src/face/arkit-solve';
import { decodeFramesFile } from '../../src/export/frames-file';
import { readTemplateGlb } from '../unit/template-glb';
import { MODEL_DIR, dropFile, fixture, hook, manifestJson, waitReady } from '../e2e/helpers';
import { writeSection } from './lib';

// The export path on real playback, in headless Chromium: the ARKit solve's main-thread time per
// frame, how well the solved weights reproduce the model's lips, and what the exports cost.

const manifest = manifestJson();
const template = readTemplateGlb(resolve(MODEL_DIR, manifest.template.file), manifest.template.mesh);
const solver = createArkitSolver(template);
const q = (a: number[], p: number) => { const s = [...a].sort((x, y) => x - y); return s[Math.min(s.length - 1, Math.floor(p * s.length))]; };

async function timedDownload(page: Page, button: string) {
  const t0 = Date.now();
  const [dl] = await Promise.all([page.waitForEvent('download', { timeout: 120_000 }), page.locator(button).click()]);
  const path = test.info().outputPath(dl.suggestedFilename());
  await dl.saveAs(path);
  const ms = Date.now() - t0;
  const b = readFileSync(path);
  return { ms, bytes: b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength) as ArrayBuffer };
}

test('export timings and ARKit fit', async ({ page }) => {
  const rows: string[] = [];
  const results: unknown[] = [];
  for (const name of ['silence_then_speech.wav', 'speech_22k.wav']) {
    await page.goto('/');
    await waitReady(page, 300_000);
    await dropFile(page, fixture(name));
    await page.waitForFunction(() => (window as any).__facepolicy.state === 'ended', null, { timeout: 300_000 });
    const h = await hook(page);
    const frames = await timedDownload(page, '#export-frames');
    const glb = await timedDownload(page, '#export-gltf');
    const file = decodeFramesFile(frames.bytes);
    const n = manifest.vertex_count * 3, count = file.header.frame_count;
    const errors: number[] = [], motion: number[] = [];
    for (let k = 1; k < count; k++) {
      const r = arkitResidual(solver, file.vertices.subarray(k * n, (k + 1) * n), file.arkitWeights!.subarray(k * 52, (k + 1) * 52), manifest.regions.lip);
      errors.push(...r.errors);
      motion.push(...r.motion);
    }
    const moving = errors.filter((_, i) => motion[i] > 0.5e-3), movingMotion = motion.filter((m) => m > 0.5e-3);
    const row = {
      file: name, frames: count,
      solveMsPerFrame: { median: q(h.arkitMs, 0.5), p90: q(h.arkitMs, 0.9), max: Math.max(...h.arkitMs) },
      lipErrorMm: { median: 1e3 * q(errors, 0.5), p95: 1e3 * q(errors, 0.95), max: 1e3 * Math.max(...errors) },
      lipMotionMm: { median: 1e3 * q(motion, 0.5) },
      movingLipErrorPercent: (100 * q(moving, 0.5)) / q(movingMotion, 0.5),
      framesFile: { ms: frames.ms, mb: frames.bytes.byteLength / 1e6 },
      gltf: { ms: glb.ms, mb: glb.bytes.byteLength / 1e6 },
    };
    results.push(row);
    rows.push(`| ${name} | ${count} | ${row.solveMsPerFrame.median.toFixed(2)} / ${row.solveMsPerFrame.p90.toFixed(2)} | ${row.lipErrorMm.median.toFixed(3)} / ${row.lipErrorMm.p95.toFixed(3)} / ${row.lipErrorMm.max.toFixed(3)} | ${row.lipMotionMm.median.toFixed(2)} | ${row.movingLipErrorPercent.toFixed(1)} % | ${row.framesFile.mb.toFixed(1)} MB, ${row.framesFile.ms} ms | ${row.gltf.mb.toFixed(1)} MB, ${row.gltf.ms} ms |`);
  }
  const table = [
    '| file | frames | ARKit solve ms/frame, main thread (median / p90) | lip error mm (median / p95 / max) | lip motion mm (median) | error / motion where lips move > 0.5 mm | frames file | glTF (with texture) |',
    '|---|---|---|---|---|---|---|---|',
    ...rows,
  ].join('\n');
  console.log(`\n${table}\n`);
  writeSection('export', 'Export: ARKit solve and fit on played frames, export sizes and times', table, results);
});
