# Sequential MLP baseline of paper Table I (layout in parkour_torchrl.modules.MLP_HIDDEN).
name: mlp_xl
