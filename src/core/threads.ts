/**
 * How many WebAssembly threads onnxruntime-web gets, and why: the reason travels with the backend
 * info, so that the badge and the benchmarks show what was chosen instead of what was asked.
 *
 * Why not simply "as many as asked": ORT's intra-op pool splits each node over its threads and
 * waits at the end of every node for all of them. The graphs are small (16 frames, 10^4 to 10^5
 * FLOPs per node, hundreds of nodes), so a thread that loses its core for a moment stalls every
 * node, and the page needs a core of its own: it renders every frame and runs the audio. On two
 * cores a second ORT thread therefore made steps slower (p95 142-175 ms against 99-132 ms with
 * one, docs/bench.md), never faster. One core is left to the page, and no more than four threads
 * are used, past which these node sizes have too little work to split.
 */
export const MAX_WASM_THREADS = 4;

export interface ThreadChoice {
  threads: number;
  /** Why this many, in words for the badge's tooltip and the benchmark's table. */
  reason: string;
}

export interface ThreadContext {
  /** Threads the page asked for; 0 or less lets the runtime choose. */
  requested: number;
  /** navigator.hardwareConcurrency (0 or missing counts as 1). */
  cores: number;
  /** Threads need SharedArrayBuffer, i.e. a cross-origin isolated page (COOP + COEP). */
  crossOriginIsolated: boolean;
}

export function chooseWasmThreads({ requested, cores, crossOriginIsolated }: ThreadContext): ThreadChoice {
  const n = Math.max(1, Math.floor(cores) || 1);
  const asked = Number.isFinite(requested) && requested > 0 ? Math.floor(requested) : 0;
  if (!crossOriginIsolated) {
    return { threads: 1, reason: `1 thread: the page is not cross-origin isolated (it needs the COOP and COEP headers), so WebAssembly cannot share memory between threads${asked > 1 ? ` (${asked} were asked for)` : ''}` };
  }
  const spare = Math.max(1, Math.min(MAX_WASM_THREADS, n - 1));
  if (asked === 0) {
    return { threads: spare, reason: `${spare} thread${spare > 1 ? 's' : ''}, chosen: one per core of ${n}, less one left to the page's rendering and audio, at most ${MAX_WASM_THREADS}` };
  }
  if (asked <= spare) return { threads: asked, reason: `${asked} thread${asked > 1 ? 's' : ''}, as asked` };
  const why = asked > n - 1
    ? `this machine has ${n} core${n > 1 ? 's' : ''} and one is left to the page (more threads than spare cores make every graph call wait for a thread that lost its core)`
    : `more than ${MAX_WASM_THREADS} threads have too little work per node to split in these graphs`;
  return { threads: spare, reason: `${spare} thread${spare > 1 ? 's' : ''}: ${asked} were asked for, but ${why}` };
}
