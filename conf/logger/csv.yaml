# metrics.csv in <run dir>/csv.
csv:
  save_dir: ${paths.output_dir}
  name: csv
  version: ""
