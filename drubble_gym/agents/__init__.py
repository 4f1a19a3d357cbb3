"""The shipped agents' files: ``<env id>.npz`` (a portable policy) and ``<env id>.json``
(its record); read them with :func:`drubble_gym.controllers.pretrained`."""
