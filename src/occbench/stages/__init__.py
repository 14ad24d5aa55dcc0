"""LightningModules that own training logic: visfrontier, occlusion_mae, gaussian_pretrain, semantic_tuning."""
