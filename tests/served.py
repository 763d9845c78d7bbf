"""What the tests of served rigs share (a helper module, not a test file).

A rig served in real time, or in lockstep with a host in another thread or process, answers
when the machine schedules it: a loaded CI host (both cores busy with other work) may not
run the server for seconds. Tests wait this long for what a served rig owes; a rig that
answers passes at once, so the figure costs nothing unless something is wrong.
"""

#: Reply and read timeout (wall s) for a rig served on a thread or in another process.
SERVED_S = 60.0
