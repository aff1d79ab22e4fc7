import { describeGoldenModel } from './golden-suite';
import { MODEL_DIR } from './golden';

// The shipped model's golden vectors, run through onnxruntime-web's WASM backend under Node
// (tests/unit/closure.test.ts runs the same checks on a guided export).
describeGoldenModel('golden vectors (onnxruntime-web WASM in Node)', () => MODEL_DIR);
