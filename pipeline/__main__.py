import sys

# A Ctrl-C while `pipeline.cli` is imported, or after that but before `main` has installed its own
# handling, is one line and exit 130 too (`main` handles everything from its first line on).
try:
    from pipeline.cli import main

    main()
except KeyboardInterrupt:
    print("interrupted", file=sys.stderr)
    sys.exit(130)
