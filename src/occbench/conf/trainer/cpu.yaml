_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
min_epochs: 1
max_epochs: 10
check_val_every_n_epoch: 1
log_every_n_steps: 5
deterministic: false
num_sanity_val_steps: 0
on_nonfinite: stop          # a NaN/inf loss term stops the run naming it; `skip` skips such batches instead
channels_last: false        # convolution weights NHWC/NDHWC (occbench.callbacks.ChannelsLast), for GPUs under mixed precision
