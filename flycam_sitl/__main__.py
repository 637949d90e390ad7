try:  # a SIGINT while the interpreter imports the CLI, before its handler is installed: a quiet stop
    from flycam_sitl.apps.cli import main
except KeyboardInterrupt:
    raise SystemExit(130) from None

raise SystemExit(main())
