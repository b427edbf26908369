# What a run writes (torch_effort.config.OutputConfig; docs/outputs.md), all under Hydra's run
# directory: the summary table, results.json, coefficients.pt, a figure of the solution
# (solution.png) and, for a model with a geometry, an animation (animation.gif). A multirun also
# draws effort_vs_duration.png in its sweep folder.
defaults:
  - outputs_schema
  - _self_

name: default
folder: .               # figures, animations and motion files: the run directory (or a folder in it)
summary: true           # log the summary table
results: true           # results.json
coefficients: true      # coefficients.pt
plot:
  enabled: auto         # auto: if the plot extra is installed (else a one-line note); true: else an error
  formats: [png]        # png, svg
  elements: null        # an index or a list; null: the first four
  n_times: 400
  sweep: true           # a multirun: effort_vs_duration.<format> in the sweep folder
animation:
  when: auto            # auto: if the model has a geometry and the plot extra is installed; always: else an error; never
  formats: [gif]        # gif, mp4
  element: 0
  fps: 20.0
  duration: 10.0        # playback seconds; null: one model time unit per second
  time_range: null      # [start, end] within [t0, t1]; null: all of it
  size: 480             # pixels (width = height), a multiple of 16
motion:
  formats: []           # csv, gltf (.glb), bvh
  fps: 30.0
  time_range: null
  element: 0
