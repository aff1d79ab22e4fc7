import { execFileSync, spawnSync } from 'node:child_process';
import { cpSync, readdirSync } from 'node:fs';
import { basename, join, resolve } from 'node:path';

export const ROOT = resolve(import.meta.dirname, '../../..');

export interface PackedFile { path: string; size: number }
export interface Packed { tarball: string; size: number; unpackedSize: number; files: PackedFile[] }

/**
 * `npm pack` of the repository into `dir`, as a publish would make it: `prepack` builds dist-lib/
 * first, so this also works in a fresh clone.
 */
export function packLibrary(dir: string): Packed {
  const out = execFileSync('npm', ['pack', '--json', '--pack-destination', dir], { cwd: ROOT, encoding: 'utf8', stdio: ['ignore', 'pipe', 'pipe'], maxBuffer: 64 << 20 });
  const [info] = JSON.parse(out.slice(out.indexOf('['))) as { filename: string; size: number; unpackedSize: number; files: PackedFile[] }[];
  return { tarball: join(dir, basename(info.filename)), size: info.size, unpackedSize: info.unpackedSize, files: info.files };
}

/**
 * A fresh copy of examples/vite-app in `dir` with the packed library installed into it, offline:
 * the library from its tarball, three.js from a tarball of the repository's copy (the same
 * version a user installs beside the library), Vite linked from the repository (a build tool; a
 * registry-free machine has no other). Returns the app's folder.
 */
export function installViteApp(dir: string, tarball: string): string {
  const app = join(dir, 'vite-app');
  const skip = new Set(['node_modules', 'dist', 'package-lock.json']);
  cpSync(resolve(ROOT, 'examples/vite-app'), app, {
    recursive: true,
    filter: (src) => !skip.has(basename(src)) && !src.includes(join('public', 'facepolicy')) && !src.includes(join('public', 'models')),
  });
  execFileSync('npm', ['pack', '--ignore-scripts', '--pack-destination', dir, resolve(ROOT, 'node_modules/three')], { cwd: dir, stdio: 'pipe' });
  const three = readdirSync(dir).find((f) => /^three-\d.*\.tgz$/.test(f));
  if (!three) throw new Error(`npm pack of node_modules/three wrote no tarball into ${dir}`);
  execFileSync('npm', ['install', '--offline', '--no-audit', '--no-fund', tarball, join(dir, three), resolve(ROOT, 'node_modules/vite')], { cwd: app, stdio: 'pipe' });
  return app;
}

/** `vite build` of the app; returns the build folder and what Vite printed (warnings). */
export function buildViteApp(app: string): { dist: string; output: string } {
  const run = spawnSync(join(app, 'node_modules/.bin/vite'), ['build', '--logLevel', 'warn'], { cwd: app, encoding: 'utf8' });
  const output = `${run.stdout}${run.stderr}`;
  if (run.status !== 0) throw new Error(`vite build of ${app} failed (${run.status ?? run.signal}):\n${output}`);
  return { dist: join(app, 'dist'), output };
}
