# Everything: the default outputs, the figure as PNG and SVG, the animation as GIF and MP4, and
# motion files (CSV, glTF .glb, BVH) of element 0. glTF and BVH need a model with a geometry.
defaults:
  - outputs_schema
  - _self_

name: all
plot:
  formats: [png, svg]
animation:
  formats: [gif, mp4]
motion:
  formats: [csv, gltf, bvh]
