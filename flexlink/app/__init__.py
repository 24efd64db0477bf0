"""The application: the configuration, the runs of the tasks, result files, the pipeline and the
studies."""
