# Lightning Trainer arguments: the defaults are the schema's (undemon.config.TrainerConfig: one device,
# 240K steps, validation every 2000 steps, outputs in the run directory). The other trainer options build on
# this one and state what differs.
