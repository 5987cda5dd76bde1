"""The paper's Fig. 2 as a lab makes it: many tails, diameters and amplitudes, one collapse.

* :mod:`.spec`: the campaign file (data sets: tail, amplitude, bags or sweep folders) or a folder
  of sweeps.
* :mod:`.virtual`: the paper's own campaign made on the virtual rig (one sweep per data set).
* :mod:`.tasks`: one bag analysed as ``robochlam analyze`` does (a picklable task), one data
  set fitted as ``robochlam fit`` does, the content hash of a task.
* :mod:`.engines`: where the tasks run: in-process, a process pool, a Dask distributed cluster.
* :mod:`.collapse`: calF against calL per data set, chi^2 against each theory, the peak, Fig. 2.
* :mod:`.runner`: :func:`run_campaign`, the output folder, the cache and resume.

All of it is ROS-free; :mod:`.engines` imports ``distributed`` only for ``--scheduler``.
"""
