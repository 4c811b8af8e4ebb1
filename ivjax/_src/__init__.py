"""ivjax's implementation modules. Their public names are re-exported by the public modules
(``ivjax.interval``, ``ivjax.lift``, ...) and the package ``ivjax``; anything else here is
private and may change."""
