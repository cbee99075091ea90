import sys

try:  # a Ctrl-C after `pipeline.cli` is imported but before `main` has installed its handling
    from pipeline.cli import main
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    sys.exit(130)

main()
