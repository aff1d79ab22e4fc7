import { existsSync, readdirSync, readFileSync, statSync } from 'node:fs';
import { dirname, join, relative, resolve } from 'node:path';

/**
 * The import graph of the TypeScript sources, from their import specifiers (typescript 7 has no
 * compiler API to ask). Covers `import … from`, `export … from`, side-effect `import '…'` and
 * `import('…')`, type-only ones included; only relative specifiers are followed.
 */
const SPECIFIER = /(?:^|[^\w.$])(?:import|export)\s*(?:type\s+)?(?:[\w*${}\s,]+?\s+from\s+)?['"]([^'"]+)['"]|import\(\s*['"]([^'"]+)['"]\s*\)/g;

export function specifiers(source: string): string[] {
  const code = source.replace(/\/\*[\s\S]*?\*\//g, '').replace(/(^|[^:'"`])\/\/.*$/gm, '$1');
  return [...code.matchAll(SPECIFIER)].map((m) => m[1] ?? m[2]);
}

/** Files (path -> source) to edges (path -> resolved paths of the files it imports). */
export function importGraph(files: Map<string, string>): Map<string, string[]> {
  const graph = new Map<string, string[]>();
  for (const [file, source] of files) {
    const targets = specifiers(source).filter((s) => s.startsWith('.')).map((s) => {
      const base = join(dirname(file), s.split('?')[0]);
      return [base, `${base}.ts`, join(base, 'index.ts')].find((p) => files.has(p)) ?? base;
    });
    graph.set(file, targets);
  }
  return graph;
}

/** Every import cycle, each as the files around it (first file repeated at the end). */
export function findCycles(graph: Map<string, string[]>): string[][] {
  const cycles: string[][] = [];
  const state = new Map<string, 'open' | 'done'>();
  const path: string[] = [];
  const visit = (f: string) => {
    state.set(f, 'open');
    path.push(f);
    for (const t of graph.get(f) ?? []) {
      if (state.get(t) === 'open') cycles.push([...path.slice(path.indexOf(t)), t]);
      else if (!state.has(t) && graph.has(t)) visit(t);
    }
    path.pop();
    state.set(f, 'done');
  };
  for (const f of [...graph.keys()].sort()) if (!state.has(f)) visit(f);
  return cycles;
}

/** The .ts files under `dirs` (relative to `root`), by path relative to `root`. */
export function readSources(root: string, dirs: string[]): Map<string, string> {
  const files = new Map<string, string>();
  const walk = (dir: string) => {
    for (const name of readdirSync(dir)) {
      const p = join(dir, name);
      if (statSync(p).isDirectory()) walk(p);
      else if (p.endsWith('.ts')) files.set(relative(root, p), readFileSync(p, 'utf8'));
    }
  };
  for (const d of dirs) if (existsSync(resolve(root, d))) walk(resolve(root, d));
  return files;
}
