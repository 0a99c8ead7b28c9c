# Dask settings for the processes that solve assembler_ros tasks. An embedded
# `--scheduler local:N` cluster applies this file; for workers you start yourself:
#   DASK_CONFIG=<this file> dask worker tcp://HOST:8786 --nworkers -1 --nthreads 1
distributed:
  nanny:
    pre-spawn-environ:
      # Dask's 65536 fixes glibc's mmap threshold at 128 KiB: MUMPS then maps and unmaps
      # its work arrays on every solve (page faults; solves ~25 % slower). Unset, glibc adapts.
      MALLOC_TRIM_THRESHOLD_: null
  worker:
    profile:
      enabled: false  # the statistical profiler feeds the dashboard; its wake-ups take the GIL
  admin:
    system-monitor:
      interval: 2s  # dashboard figures too
