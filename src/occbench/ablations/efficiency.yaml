# Model efficiency (VisHall3D §5): parameters, training memory and inference time per frame. The
# paper's rows are quoted; ours are measured by `python -m occbench.bench` (see docs/benchmarks.md).
title: Efficiency (parameters, memory, seconds per frame)
source: VisHall3D (Lu et al., 2025), efficiency table (§5)
paper_data: SemanticKITTI test, one GPU
kind: bench
metrics:
  params_m: params (M)
  memory_mb: memory (MB)
  seconds: time (s/frame)
rows:
  - name: monoscene
    label: MonoScene
    paper: {params_m: 149.5, memory_mb: 19041, seconds: 0.49}
  - name: cgformer
    label: CGFormer
    paper: {params_m: 122.4, memory_mb: 19330, seconds: 0.41}
  - name: vishall3d
    label: VisHall3D
    paper: {params_m: 127.8, memory_mb: 22597, seconds: 0.34}
