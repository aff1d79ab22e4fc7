import { execFileSync } from 'node:child_process';
import { createHash } from 'node:crypto';
import { existsSync, mkdirSync, readFileSync, writeFileSync } from 'node:fs';
import { cpus, freemem, loadavg, release, totalmem } from 'node:os';
import { resolve } from 'node:path';
import { manifest, MODEL_DIR, OUT, readSections, ROOT } from './lib';

/** The machine a run was measured on, as the JSON records it. */
export function machine(): Record<string, unknown> {
  const osRelease = existsSync('/etc/os-release') ? /PRETTY_NAME="([^"]*)"/.exec(readFileSync('/etc/os-release', 'utf8'))?.[1] : undefined;
  let chromium = 'unknown';
  try { chromium = execFileSync(process.env.CHROMIUM_PATH ?? '/usr/bin/chromium', ['--version'], { encoding: 'utf8', stdio: ['ignore', 'pipe', 'ignore'] }).trim(); } catch { /* reported as unknown */ }
  const manifestBytes = readFileSync(resolve(MODEL_DIR, 'manifest.json'));
  return {
    cpu: cpus()[0]?.model, cores: cpus().length, memoryGiB: +(totalmem() / 2 ** 30).toFixed(1), freeMemoryGiB: +(freemem() / 2 ** 30).toFixed(1),
    os: `${osRelease ?? 'Linux'} (kernel ${release()})`,
    // 1, 5 and 15 minute load averages: above the core count, other work shared the machine.
    loadAverageAtStart: process.env.BENCH_LOAD_START, loadAverage: loadavg().map((x) => +x.toFixed(2)),
    node: process.version, chromium,
    onnxruntimeWeb: JSON.parse(readFileSync(resolve(ROOT, 'node_modules/onnxruntime-web/package.json'), 'utf8')).version,
    model: { name: manifest.name, dir: MODEL_DIR, manifestSha256: createHash('sha256').update(manifestBytes).digest('hex'), files: manifest.files },
  };
}

/** After every section: one JSON file for the run and the tables again, in order. */
export default function report(): void {
  const sections = readSections();
  if (sections.length === 0) return;
  const now = new Date();
  const stamp = now.toISOString().replace(/[:]/g, '-').replace(/\..*/, '');
  mkdirSync(OUT, { recursive: true });
  const file = resolve(OUT, `bench-${stamp}.json`);
  const m = machine();
  writeFileSync(file, JSON.stringify({ date: now.toISOString(), machine: m, sections }, null, 1));
  const md = [
    `# FacePolicy benchmark, ${now.toISOString()}`,
    '',
    `${m.cpu}, ${m.cores} cores, ${m.memoryGiB} GiB, ${m.os}; ${m.chromium}; onnxruntime-web ${m.onnxruntimeWeb}; model ${manifest.name} (manifest sha256 ${(m.model as { manifestSha256: string }).manifestSha256.slice(0, 12)}…); load average (1/5/15 min) at the start ${m.loadAverageAtStart ?? '?'}, at the end ${(m.loadAverage as number[]).join(' ')}`,
    '',
    ...sections.flatMap((s) => [`## ${s.title}`, '', s.text, '']),
  ].join('\n');
  writeFileSync(resolve(OUT, `bench-${stamp}.md`), md);
  console.log(`\n${md}\nwritten: ${file}\n`);
}
