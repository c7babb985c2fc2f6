"""The schema of synthetic training shards, shared by their writer (slam_prior.synthetic.shards) and the
trainer's reader (slam_prior.train.data), so that training does not import the renderer."""

FORMAT = "slam_prior.synthetic.shards/1"
INDEX_FILE = "index.json"
# arrays of one clip file: rgb F×H×W×3 uint8, depth F×H×W float32 metres, normal F×H×W×3 float16,
# semantic F×H×W uint8, K 3×3 float64, pose F×4×4 float64 T_wc, timestamp F float64
