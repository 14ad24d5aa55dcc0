# @package _global_
defaults:
  - override /data: tiny
  - override /model: tiny
  - override /logger: csv

exp_name: tiny
trainer:
  max_epochs: 2
callbacks:
  rich_progress_bar: null
