"""Notices of the library (a long compile has begun) go through the standard ``logging``
module, on the ``"ivjax"`` logger: shown on stderr by default, silenced by its level."""

import logging
import os
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np

import ivjax as iv

NOTICE = "compiling the validated integrator"
QUICK = dict(order=2, method="box")  # a compile of a second or two


def _box():
    return iv.Interval(np.array([0.9]), np.array([1.1]))


def _notices(caplog):
    return [r for r in caplog.records if r.name == "ivjax.compile" and NOTICE in r.getMessage()]


def test_the_compile_notice_is_logged_once_per_new_model_at_info(caplog):
    def decay(x):
        return -x

    t = jnp.linspace(0.0, 0.5, 3)
    with caplog.at_level(logging.INFO, logger="ivjax"):
        iv.integrate(decay, _box(), t, **QUICK)
        first = _notices(caplog)
        caplog.clear()
        iv.integrate(decay, _box(), t, **QUICK)  # the same model and options: compiled already
        second = _notices(caplog)
    assert len(first) == 1 and first[0].levelno == logging.INFO
    message = first[0].getMessage()
    assert message.startswith("ivjax.integrate: ") and "decay" in message and "order 2, box" in message
    assert second == []


def test_the_ivjax_logger_level_silences_the_notice(caplog):
    def growth(x):
        return 0.5 * x

    logger = logging.getLogger("ivjax")
    level = logger.level
    try:
        logger.setLevel(logging.WARNING)
        with caplog.at_level(logging.INFO):  # the root logger; ivjax's own level still applies
            iv.integrate(growth, _box(), jnp.linspace(0.0, 0.5, 3), **QUICK)
        assert _notices(caplog) == []
    finally:
        logger.setLevel(level)


def test_importing_ivjax_shows_notices_on_stderr_unless_silenced():
    """In a fresh process with no logging configured: the notice is a bare line on stderr
    (as the ``print`` it replaced), and ``setLevel(logging.WARNING)`` silences it."""
    script = textwrap.dedent(
        """
        import logging
        import jax.numpy as jnp
        import ivjax as iv

        box = iv.Interval(jnp.array([0.9]), jnp.array([1.1]))
        t = jnp.linspace(0.0, 0.5, 3)

        def shown(x):
            return -x

        def hidden(x):
            return -2.0 * x

        iv.integrate(shown, box, t, order=2, method="box")
        iv.integrate(shown, box, t, order=2, method="box")
        logging.getLogger("ivjax").setLevel(logging.WARNING)
        iv.integrate(hidden, box, t, order=2, method="box")
        """
    )
    env = {**os.environ, "IVJAX_NO_CACHE": "1"}
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = [line for line in run.stderr.splitlines() if NOTICE in line]
    assert len(lines) == 1, run.stderr
    assert lines[0].startswith("ivjax.integrate: compiling the validated integrator for shown (order 2, box)")


def test_an_application_handler_gets_the_notice_once():
    """With ``logging.basicConfig`` the application's handler shows the notice and ivjax's
    default one stands aside: one line, not two."""
    script = textwrap.dedent(
        """
        import logging
        import jax.numpy as jnp
        import ivjax as iv

        logging.basicConfig(format="app: %(name)s %(message)s")
        iv.integrate(lambda x: -x, iv.Interval(jnp.array([0.9]), jnp.array([1.1])),
                     jnp.linspace(0.0, 0.5, 3), order=2, method="box")
        """
    )
    env = {**os.environ, "IVJAX_NO_CACHE": "1"}
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = [line for line in run.stderr.splitlines() if NOTICE in line]
    assert len(lines) == 1 and lines[0].startswith("app: ivjax.compile ivjax.integrate: "), run.stderr
