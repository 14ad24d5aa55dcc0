_target_: tiny_stage.TinyDataModule
num_train: 32
num_val: 8
batch_size: 4
seed: ${seed}
delay: 0.0
