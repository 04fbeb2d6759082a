"""The error classes under the module path of Jaxonomy 3.1 (`jaxonomy.framework.error`).

The same classes as `jaxonomy.framework.errors`, not copies: catching one by
either path catches the other.

```python
from jaxonomy.framework.error import BlockParameterError, StaticError
from jaxonomy.framework.errors import ParameterError

assert issubclass(ParameterError, BlockParameterError) and issubclass(BlockParameterError, StaticError)
```
"""

from __future__ import annotations

from .errors import *  # noqa: F401,F403
from .errors import __all__  # noqa: F401
