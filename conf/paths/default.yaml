# Every path the run reads or writes: the defaults are the schema's (undemon.config.PathsConfig: the project
# root from $UNDEMON_ROOT or the working directory, data/ and logs/ under it, the run directory Hydra's).
# Another paths option (e.g. conf/paths/cluster.yaml) states what differs.
