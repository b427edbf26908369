# The label search through a surrogate's own hypotheses (surrogate.hypotheses.hypothesis_search):
# BasinHopping(rounds=hop_rounds, k=hop_k, first=HypothesisStart(OnnxWarmStart(surrogate), flip=...)):
# per problem its zero start, the surrogate's K hypotheses (and, with flip, each with those
# coordinates bent the other way) in one batch, the lowest converged kept, then rounds of hop_k
# perturbations around it. On 32 new monkey problems (docs/families.md, twelfth session) it found a
# lower label than search=labels on 26 and a higher one on none, at 4.3 instead of 7.3 s a problem.
# The manifest records the ONNX file's sha256 (a folder refuses to resume with another network).
#   python -m torch_effort.generate +dataset=monkey_posture search=hypotheses \
#       search.surrogate=surrogate/artifacts/monkey_posture.onnx 'search.flip=[alpha]' output=...
_target_: surrogate.hypotheses.hypothesis_search
kind: hypotheses
surrogate: ???          # the surrogate's .onnx file (of this family and transcription)
hypotheses: null        # solve only this many of lowest predicted effort (null: all K)
flip: []                # coordinate names whose hypotheses are also solved bent the other way
max_iterations: null    # the hypotheses' own iteration cap (null: the solver's)
margin: 0.0             # widen the surrogate's training ranges by this share before starting cold
hop_rounds: 1           # rounds of basin hopping after it (0: none)
hop_k: 4
hop_scale: 0.3
hop_decay: 1.0
seed: 0                 # generation replaces it by the shard's seed
effort_tolerance: 1.0e-6
coefficient_tolerance: 1.0e-3
