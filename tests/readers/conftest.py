import sys
from pathlib import Path

# the fixture writers (_reader_fixtures) live beside the tests
sys.path.insert(0, str(Path(__file__).parent))
