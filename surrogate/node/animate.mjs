// Runs a torch-effort surrogate with onnxruntime-node: named problem values -> coefficients and,
// at the requested frame times, the pose (position and velocity of every coordinate). No Python.
//
//   node animate.mjs <coefficients.onnx> <pose.onnx> <request.json>
//
// request.json: {"problems": [{"start.q": 0.8, ..., "duration": 2.0, "parameters.m": 1.0}, ...],
//                "times": [[0.0, 0.5, ...], ...]}   (one row of frame times per problem, from its start)
// Prints one JSON object: coordinates, input_names, and per graph output {dims, data} (row-major).
// The input layout (input_names) and the coordinate names come from each file's JSON sidecar
// (<file>.onnx.json), written by surrogate.export.
import { readFileSync } from "node:fs";
import * as ort from "onnxruntime-node";

function sidecar(path) {
  return JSON.parse(readFileSync(`${path}.json`, "utf8"));
}

// The (B, n_inputs) float32 input tensor from named values, in the file's layout.
function inputTensor(problems, inputNames) {
  const data = new Float32Array(problems.length * inputNames.length);
  problems.forEach((problem, b) => {
    inputNames.forEach((name, j) => {
      if (!(name in problem)) {
        throw new Error(`problems[${b}]: missing input ${JSON.stringify(name)}; the inputs are ${inputNames.join(", ")}`);
      }
      data[b * inputNames.length + j] = problem[name];
    });
  });
  return new ort.Tensor("float32", data, [problems.length, inputNames.length]);
}

// The (B, F) float32 frame times (every problem the same number of frames).
function timesTensor(times) {
  const frames = times[0].length;
  if (times.some((row) => row.length !== frames)) {
    throw new Error(`times: expected ${frames} frames in every row`);
  }
  return new ort.Tensor("float32", Float32Array.from(times.flat()), [times.length, frames]);
}

function plain(tensor) {
  return { dims: Array.from(tensor.dims), data: Array.from(tensor.data) };
}

async function main([coefficientsPath, posePath, requestPath]) {
  if (!requestPath) {
    throw new Error("usage: node animate.mjs <coefficients.onnx> <pose.onnx> <request.json>");
  }
  const request = JSON.parse(readFileSync(requestPath, "utf8"));
  const coefficientsInfo = sidecar(coefficientsPath);
  const poseInfo = sidecar(posePath);
  const inputNames = coefficientsInfo.metadata["torch_effort.input_names"];
  const options = { intraOpNumThreads: 1, executionProviders: ["cpu"] };
  const coefficientsGraph = await ort.InferenceSession.create(coefficientsPath, options);
  const poseGraph = await ort.InferenceSession.create(posePath, options);

  const inputs = inputTensor(request.problems, JSON.parse(inputNames));
  const { coefficients } = await coefficientsGraph.run({ inputs });
  const { position, velocity } = await poseGraph.run({ inputs, times: timesTensor(request.times) });
  const result = {
    coordinates: JSON.parse(poseInfo.metadata["torch_effort.coordinates"]),
    input_names: JSON.parse(inputNames),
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
