"""What the nodes need from the operating system: scheduling (``sched``) and the validation worker
process (``background``). Not numerics: :mod:`clid_ros.core` never imports this package."""
