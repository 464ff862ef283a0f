# Lightning Trainer arguments: the defaults are the schema's (undemon.config.TrainerConfig: one device,
# 240K steps, validation every 2000 steps, outputs in the run directory). The other trainer options build on
# this one and state what differs.

# bf16 autocast where the CPU has native bf16 (AMX or AVX512-BF16), fp32 elsewhere; trainer=gpu states
# its own. Here, not in a recipe, so that a trainer chosen on the command line keeps its precision.
precision: ${undemon_cpu_precision:}
