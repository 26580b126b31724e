# Warnings and errors on the console; procrl.train writes its own log file
# (<run_dir>/train.log), so hydra writes none.
version: 1
formatters:
  simple:
    format: "[%(asctime)s][%(name)s][%(levelname)s] %(message)s"
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stderr
    level: WARNING
root:
  level: INFO
  handlers: [console]
disable_existing_loggers: false
