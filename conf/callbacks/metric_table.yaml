# @package callbacks
# The depth metrics (Abs Rel, Sq Rel, RMSE, RMSE log, δ<1.25, δ<1.25², δ<1.25³) of every validation and
# of the test: a markdown table as TensorBoard text (val/metric_table, test/metric_table), one row
# appended per validation to <output_dir>/<filename>.csv, and <output_dir>/<filename>.md rewritten.
metric_table:
  _target_: undemon.callbacks.MetricTable
  filename: metrics_table
  output_dir: ${paths.output_dir}
