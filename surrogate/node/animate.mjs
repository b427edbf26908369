// Runs a torch-effort surrogate's two graphs on named problem values and frame times; no Python.
//
//   node animate.mjs [--runtime node|web] <coefficients.onnx> <pose.onnx> <request.json>
//
// --runtime node (default): onnxruntime-node on the CPU; --runtime web: onnxruntime-web's
// WebAssembly backend, the one browsers run, here under Node.js.
// request.json: {"problems": [{"start.q": 0.8, ..., "duration": 2.0, "parameters.m": 1.0}, ...],
//                "times": [[0.0, 0.5, ...], ...]}   (one row of frame times per problem, from its start)
// Prints one JSON object: coordinates, input_names, and coefficients, position and velocity as
// {dims, data} (row-major). The layout comes from the coefficient file's sidecar (<file>.onnx.json).
import { readFileSync } from "node:fs";
import { animate, loadSurrogate } from "./surrogate.mjs";

async function runtime(name) {
  if (name === "web") {
    const ort = await import("onnxruntime-web");
    ort.env.wasm.numThreads = 1;
    const options = { executionProviders: ["wasm"] };
    return { ort, options };
  }
  if (name === "node") {
    const ort = await import("onnxruntime-node");
    const options = { executionProviders: ["cpu"], intraOpNumThreads: 1 };
    return { ort, options };
  }
  throw new Error(`--runtime: expected node or web, got ${JSON.stringify(name)}`);
}

function plain(tensor) {
  return { dims: Array.from(tensor.dims), data: Array.from(tensor.data) };
}

async function main(args) {
  const [name, files] = args[0] === "--runtime" ? [args[1], args.slice(2)] : ["node", args];
  const [coefficientsPath, posePath, requestPath] = files;
  if (!requestPath) {
    throw new Error("usage: node animate.mjs [--runtime node|web] <coefficients.onnx> <pose.onnx> <request.json>");
  }
  const { ort, options } = await runtime(name);
  const request = JSON.parse(readFileSync(requestPath, "utf8"));
  const sidecar = JSON.parse(readFileSync(`${coefficientsPath}.json`, "utf8"));
  const coefficientsBytes = new Uint8Array(readFileSync(coefficientsPath));
  const poseBytes = new Uint8Array(readFileSync(posePath));
  const surrogate = await loadSurrogate(ort, coefficientsBytes, poseBytes, sidecar, options);
  const { coefficients, position, velocity } = await animate(surrogate, request.problems, request.times);
  const result = {
    runtime: name,
    coordinates: surrogate.coordinates,
    input_names: surrogate.inputNames,
    coefficients: plain(coefficients),
    position: plain(position),
    velocity: plain(velocity),
  };
  process.stdout.write(`${JSON.stringify(result)}\n`);
}

main(process.argv.slice(2)).catch((error) => {
  process.stderr.write(`${error.stack ?? error}\n`);
  process.exit(1);
});
