_target_: tiny_stage.TinyStage
optim: {lr: 0.05, weight_decay: 0.0, warmup_iters: 2, milestones: [], gamma: 0.1}
init_from: null
nan_batches: []
