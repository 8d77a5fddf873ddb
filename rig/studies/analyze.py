"""`rig analyze`: the analysis an article declares (ANALYSIS = "module:function" in one of
its packages, function(setup, args) -> exit status): the closed-centre rig's linear
analysis, the power steering's modal analysis; an article without one is refused."""
import importlib

from rig.errors import RigInputError


def analysis_for(setup):
    """The analysis `rig analyze` runs for the setup's article."""
    spec = setup.article.analysis
    if spec is None:
        from rig.config.articles import article, known_articles
        have = [n for n in known_articles() if article(n, "analyze").analysis is not None]
        raise RigInputError(setup.bench_path, f"rig analyze has analyses for "
                                              f"{', '.join(have)}; article "
                                              f"{setup.article_name} has none")
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)
