"""Controllers: they see measurements and terrain queries only through the declared
interface in :mod:`hemob_mj.controllers.base`, so an oracle and an estimating
controller are interchangeable."""
