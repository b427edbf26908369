// A torch-effort surrogate in JavaScript, for onnxruntime-node (Node.js) and onnxruntime-web (browsers):
// named problem values -> basis coefficients, and at frame times the pose (position and velocity of
// every coordinate). The runtime module and the files' bytes are given by the caller, so the same
// code runs in both (animate.mjs reads files in Node.js; a page would fetch them).

// Both graphs of a surrogate, ready to run. `ort`: the onnxruntime module; `coefficientsBytes`,
// `poseBytes`: the two .onnx files (Uint8Array); `sidecar`: the coefficient file's JSON sidecar
// (<file>.onnx.json, parsed), which gives the input layout and the coordinate names.
export async function loadSurrogate(ort, coefficientsBytes, poseBytes, sidecar, options = {}) {
  const coefficients = await ort.InferenceSession.create(coefficientsBytes, options);
  const pose = await ort.InferenceSession.create(poseBytes, options);
  const metadata = sidecar.metadata;
  return {
    ort,
    coefficients,
    pose,
    inputNames: JSON.parse(metadata["torch_effort.input_names"]),
    coordinates: JSON.parse(metadata["torch_effort.coordinates"]),
  };
}

// The (B, n_inputs) float32 input tensor from named values ({"start.q": 0.8, ...}), in the file's layout.
export function inputTensor(surrogate, problems) {
  const names = surrogate.inputNames;
  const data = new Float32Array(problems.length * names.length);
  problems.forEach((problem, b) => {
    names.forEach((name, j) => {
      if (!(name in problem)) {
        throw new Error(`problems[${b}]: missing input ${JSON.stringify(name)}; the inputs are ${names.join(", ")}`);
      }
      data[b * names.length + j] = problem[name];
    });
  });
  return new surrogate.ort.Tensor("float32", data, [problems.length, names.length]);
}

// The (B, F) float32 frame times, measured from the start of each motion (every row F frames).
export function timesTensor(surrogate, times) {
  const frames = times[0].length;
  if (times.some((row) => row.length !== frames)) {
    throw new Error(`times: expected ${frames} frames in every row`);
  }
  return new surrogate.ort.Tensor("float32", Float32Array.from(times.flat()), [times.length, frames]);
}

// Coefficients (B, n_variables) and the pose: position and velocity (B, F, n_coordinates), row-major.
export async function animate(surrogate, problems, times) {
  const inputs = inputTensor(surrogate, problems);
  const { coefficients } = await surrogate.coefficients.run({ inputs });
  const { position, velocity } = await surrogate.pose.run({ inputs, times: timesTensor(surrogate, times) });
  return { coefficients, position, velocity };
}
